"""Reading ``.npz`` files without trusting their bytes: the one reader of the product's
arrays on disk (a dataset object's ``samples.npz``, a recall model's basis and memory).

:func:`read_npz` returns exactly the arrays the caller names, each of the dtype kind and
shape it expects, or raises one error naming the file: not a zip, a truncated or
corrupt member (bad CRC), a missing array, a pickled object array, a header that
declares another shape or dtype, non-finite values where finite ones are required.
Each array's header is checked before its data is read, so a header that declares a
huge array costs nothing, and the data must fill the member exactly.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
from numpy.lib import format as npy_format

from onboard.errors import OnboardError

__all__ = ["ArraySpec", "read_npz"]

# numpy's own limit on an array header (np.load's default): a longer one is not ours.
_MAX_HEADER_BYTES = 10_000


@dataclass(frozen=True)
class ArraySpec:
    """What one array of an npz must be.

    ``kinds``: the numpy dtype kinds accepted ("f" float, "b" bool, "U" unicode text,
    "iu" integers); ``shape``: its shape, None for an axis of any length;
    ``finite``: every value finite (floats only).
    """

    kinds: str
    shape: tuple[int | None, ...]
    finite: bool = False


def _header(f: IO[bytes]) -> tuple[tuple[int, ...], np.dtype]:
    version = npy_format.read_magic(f)
    if version == (1, 0):
        shape, _, dtype = npy_format.read_array_header_1_0(f, max_header_size=_MAX_HEADER_BYTES)
    elif version == (2, 0):
        shape, _, dtype = npy_format.read_array_header_2_0(f, max_header_size=_MAX_HEADER_BYTES)
    else:
        raise ValueError(f"npy format version {version}")
    return shape, dtype


def read_npz(
    path: str | Path,
    specs: Mapping[str, ArraySpec],
    *,
    error: type[OnboardError],
    kind: str,
    remedy: str,
) -> dict[str, np.ndarray]:
    """The arrays named in ``specs`` from the npz at ``path``, each as its spec says.

    ``kind`` names the file in the messages ("samples file"); ``remedy`` is the hint of
    every error, which is an ``error`` with the path as its subject.
    """
    p = Path(path)

    def fail(what: str) -> OnboardError:
        return error(what, subject=str(p), hint=remedy)

    if not p.exists():
        raise fail(f"missing {kind}")
    if not p.is_file():  # a folder or a pipe: reading it would fail or never end
        raise fail(f"{kind} is not a regular file")
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(p) as zf:
            names = set(zf.namelist())
            for key, spec in specs.items():
                member = f"{key}.npy"
                if member not in names:
                    raise fail(f"{kind} has no array {key!r}")
                info = zf.getinfo(member)
                with zf.open(info) as f:
                    shape, dtype = _header(f)
                    header_bytes = f.tell()
                _check_header(key, shape, dtype, spec, fail)
                if header_bytes + math.prod(shape) * dtype.itemsize != info.file_size:
                    raise fail(f"{kind}: array {key!r} does not fill its member (truncated?)")
                with zf.open(info) as f:
                    arr = npy_format.read_array(f, allow_pickle=False)
                    f.read()  # to the end of the member, where zipfile checks its CRC
                out[key] = arr
    except OnboardError:
        raise
    except Exception as exc:
        # Malformed bytes reach zipfile, zlib and numpy's header parser, which raise a
        # wide and undocumented range of exceptions (BadZipFile, ValueError, EOFError,
        # zlib.error, MemoryError, ...): every one of them means this file is unusable.
        raise fail(f"{kind} is corrupt or not an npz ({type(exc).__name__})") from None
    for key, spec in specs.items():
        arr = out[key]
        if spec.finite and not np.isfinite(arr).all():
            raise fail(f"{kind}: array {key!r} holds non-finite values")
    return out


def _check_header(
    key: str,
    shape: tuple[int, ...],
    dtype: np.dtype,
    spec: ArraySpec,
    fail: Callable[[str], OnboardError],
) -> None:
    if dtype.hasobject or dtype.kind not in spec.kinds or dtype.fields is not None:
        raise fail(f"array {key!r} has dtype {dtype.str}, expected kind {spec.kinds!r}")
    expected = tuple("N" if n is None else n for n in spec.shape)
    if len(shape) != len(spec.shape) or any(
        n is not None and n != got for n, got in zip(spec.shape, shape, strict=False)
    ):
        raise fail(f"dimension mismatch: array {key!r} has shape {shape}, expected {expected}")
