"""Input fuzzing: every kind of file a command reads, mutated, through the real command.

Each file kind (scene, plan, experience memory, recall-model folder, dataset folder, OBJ
mesh) starts from valid files and is mutated by Hypothesis (derandomised by the
conftest profile): structure-aware for JSON (parse, change one path, dump), NPZ (one
array's values, dtype or shape; a model's checksums re-signed or not) and OBJ (a line,
a number, a face index, the geometry), and byte-level for every file (truncation, bit
flips, insertions, deletions, encodings, a missing file, a directory in its place).
Each mutant runs the command that reads it: ``onboard.cli.main(argv)`` or
``sim_hw.cli.main(argv)`` in a forked copy of the test process (every module imported,
~10 ms a fork), because a mutant can hang PyBullet in C where no signal reaches Python,
or crash it; the fork's faulthandler then says where. Runs are as cheap as the command
allows: ``--iterations 1``, plans of at most one push, the smallest datasets, and mostly
an object-free scene where probing objects would cost ~0.6 s per run (a fraction keeps
an object, so that the model and the memory are used, not only read).

The property, per example:

* exit 0 with a sane result (one strict JSON document of the expected shape on stdout,
  every output complete), or exit 2 with exactly one stderr line ``PROG: error: ...``
  that names the mutated file (the folder, for a folder kind) and nothing on stdout;
* never an exception escaping ``main``, never "Traceback" on stderr, no hang or crash,
  no warning printed beside the error line (a user's process would show it);
* nothing changed behind the user's back: after a refusal every file of the example's
  folder has the bytes it had; after success only the declared outputs differ.

Examples are checked and counted rather than failing at the first: one run reports
every distinct failure (deduplicated by the innermost onboard/sim_hw frame of the
exception, or by the message) with the shortest mutation that produced it, and the test
fails at the end if there was any. ``ONBOARD_FUZZ_EXAMPLES`` sets the examples per kind
(default 20, what CI runs); ``ONBOARD_FUZZ_REPORT=DIR`` writes one JSON report per kind
(and the shortest failing input of each finding) there, and
``python tests/test_fuzz_inputs.py DIR`` prints their summary (``make fuzz``).
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import math
import os
import re
import resource
import shutil
import signal
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = int(os.environ.get("ONBOARD_FUZZ_EXAMPLES", "20"))
REPORT_DIR = os.environ.get("ONBOARD_FUZZ_REPORT") or None
# A run of a valid mutant takes at most ~2 s (a dataset object) on a quiet machine, and
# several times that beside the rest of the suite on 2 cores; a real hang never returns,
# so the limit is generous: a minute.
TIMEOUT_S = float(os.environ.get("ONBOARD_FUZZ_TIMEOUT_S", "60"))
# A mutant that makes a reader allocate without bound gets a MemoryError, not the OOM
# killer of a shared machine.
MEMORY_HEADROOM_BYTES = 4 << 30

Draw = Callable[[st.SearchStrategy[Any]], Any]


def _fuzz_settings() -> settings:
    return settings(
        max_examples=EXAMPLES,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=list(HealthCheck),
    )


# == mutations ===========================================================================
# Each mutation appends a short description of what it did to ``steps``: the shortest
# description of a failure is its reproduction.


class _Raw:
    """A JSON token written verbatim where a value was (numbers Python's json would
    turn into inf or 0, integers beyond 64 bits)."""

    def __init__(self, token: str) -> None:
        self.token = token

    def __repr__(self) -> str:
        return self.token


_RAW_TOKENS = ("1e999", "-1e999", "1e-400", "123456789012345678901234567890123456789", "-0")
_SPECIAL_VALUES: tuple[Any, ...] = (
    None,
    True,
    False,
    0,
    -1,
    1,
    2**31,
    2**63,
    -(2**63) - 1,
    10**40,
    0.5,
    -0.0,
    1e308,
    -1e308,
    1e-320,
    math.nan,
    math.inf,
    -math.inf,
    "",
    "x",
    "\x00",
    "é☃\u202e",
    "NaN",
    "1e308",
    "/nonexistent/fuzz",
    "a" * 5000,
    [],
    {},
    [None],
    [[]],
    {"": None},
    [1.0, 2.0, 3.0],
    *(_Raw(t) for t in _RAW_TOKENS),
)
_JSON_OPS = ("set",) * 4 + ("number",) * 2 + ("delete", "extra", "renest", "list", "top")
_JSON_TOPS: tuple[Any, ...] = ([], 0, "x", None, "wrap-list", "wrap-dict")


def _fmt_path(path: tuple[Any, ...]) -> str:
    out = "$"
    for k in path:
        if isinstance(k, int):
            out += f"[{k}]"
        elif re.fullmatch(r"[A-Za-z_]\w*", k):
            out += f".{k}"
        else:
            out += f"[{k!r}]"
    return out


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def _put(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    """``doc`` with the value at ``path`` replaced (the root itself for ``()``)."""
    if not path:
        return value
    _get(doc, path[:-1])[path[-1]] = value
    return doc


def _derived(draw: Draw, v: Any) -> Any:
    """A value near ``v`` but of another type, sign, size or shape."""
    if isinstance(v, bool):
        options = [not v, int(v), str(v).lower(), None]
    elif isinstance(v, int | float):
        # Mild changes too: a mutant that stays valid runs the command on to its end.
        options = [-v, v * 1e6, v / 1e6, v + 1, str(v), [v], True, None]
        options += [v * 1.01, v * 0.99, v + 0.01, v - 0.01]
        if math.isfinite(v):
            options.append(int(v) if isinstance(v, float) else float(v))
    elif isinstance(v, str):
        options = ["", v * 100, v.upper(), v + "\x00", 0, [v], v[::-1]]
    elif isinstance(v, list):
        options = [[], v + v, v[:-1], v[::-1], {str(i): x for i, x in enumerate(v)}, [v], 0]
    elif isinstance(v, dict):
        half = dict(list(v.items())[: len(v) // 2])
        options = [[], list(v.values()), {}, half, [v], "x"]
    else:
        options = [0, "", {}, []]
    return draw(st.sampled_from(options))


def mutate_json_doc(draw: Draw, doc: Any, steps: list[str]) -> Any:
    """One structural change at a drawn path of a parsed JSON document."""
    op = draw(st.sampled_from(_JSON_OPS))
    paths = list(_paths(doc))
    if op == "top":
        top = draw(st.sampled_from(_JSON_TOPS))
        steps.append(f"json: replace the document by {top}")
        if top == "wrap-list":
            return [doc]
        if top == "wrap-dict":
            return {"document": doc}
        return top
    if op == "number":
        numbers = [p for p, v in paths if isinstance(v, int | float) and not isinstance(v, bool)]
        if numbers:
            path = numbers[draw(st.integers(0, len(numbers) - 1))]
            old = _get(doc, path)
            new = draw(st.sampled_from([n for n in _SPECIAL_VALUES if _is_number_like(n)]))
            if draw(st.booleans()):
                new = _derived(draw, old)
            elif draw(st.booleans()):
                new = old * draw(st.sampled_from([1.001, 0.999, 1.1, 0.9, 2.0]))
            steps.append(f"json: {_fmt_path(path)} {_short(old)} -> {_short(new)}")
            return _put(doc, path, new)
        op = "set"
    if op in ("delete", "extra", "renest", "list"):
        kinds = {
            "delete": lambda p, v: bool(p),
            "extra": lambda p, v: isinstance(v, dict | list),
            "renest": lambda p, v: True,
            "list": lambda p, v: isinstance(v, list),
        }
        chosen = [p for p, v in paths if kinds[op](p, v)]
        if not chosen:
            op = "set"
        else:
            path = chosen[draw(st.integers(0, len(chosen) - 1))]
            node = _get(doc, path)
            if op == "delete":
                del _get(doc, path[:-1])[path[-1]]
                steps.append(f"json: delete {_fmt_path(path)}")
                return doc
            if op == "extra":
                value = draw(st.sampled_from(_SPECIAL_VALUES))
                if isinstance(node, dict):
                    key = draw(st.sampled_from(["fuzz_extra", "", "format_version", "\u00e9"]))
                    if key in node:
                        key = key + "_extra"
                    node[key] = value
                    steps.append(f"json: add {_fmt_path((*path, key))} = {_short(value)}")
                else:
                    node.append(value)
                    steps.append(f"json: append {_short(value)} to {_fmt_path(path)}")
                return doc
            if op == "renest":
                how = draw(st.sampled_from(["wrap-list", "wrap-dict", "unwrap", "flip"]))
                if how == "wrap-list":
                    new = [node]
                elif how == "wrap-dict":
                    new = {"value": node}
                elif how == "unwrap" and isinstance(node, dict | list) and len(node):
                    new = next(iter(node.values())) if isinstance(node, dict) else node[0]
                elif isinstance(node, dict):
                    new = list(node.values())
                elif isinstance(node, list):
                    new = {str(i): x for i, x in enumerate(node)}
                else:
                    new = [node]
                steps.append(f"json: renest {_fmt_path(path)} ({how})")
                return _put(doc, path, new)
            how = draw(st.sampled_from(["empty", "duplicate", "reverse", "drop-last", "repeat"]))
            if how == "empty":
                new = []
            elif how == "duplicate":
                new = node + node[-1:]
            elif how == "reverse":
                new = node[::-1]
            elif how == "drop-last":
                new = node[:-1]
            else:
                new = node * 50
            steps.append(f"json: list {_fmt_path(path)} ({how})")
            return _put(doc, path, new)
    path = paths[draw(st.integers(0, len(paths) - 1))][0]
    old = _get(doc, path)
    new = _derived(draw, old) if draw(st.booleans()) else draw(st.sampled_from(_SPECIAL_VALUES))
    steps.append(f"json: {_fmt_path(path)} {_short(old)} -> {_short(new)}")
    return _put(doc, path, copy.deepcopy(new))


def _is_number_like(v: Any) -> bool:
    return isinstance(v, _Raw) or (isinstance(v, int | float) and not isinstance(v, bool))


def dump_json(draw: Draw, doc: Any) -> bytes:
    """The document as JSON text, NaN and Infinity as Python writes them, raw tokens
    verbatim."""
    tokens: list[str] = []

    def swap(node: Any) -> Any:
        if isinstance(node, _Raw):
            tokens.append(node.token)
            return f"@@RAW{len(tokens) - 1}@@"
        if isinstance(node, dict):
            return {k: swap(v) for k, v in node.items()}
        if isinstance(node, list):
            return [swap(v) for v in node]
        return node

    text = json.dumps(swap(doc), indent=draw(st.sampled_from([1, None])), ensure_ascii=False)
    for i, token in enumerate(tokens):
        text = text.replace(f'"@@RAW{i}@@"', token)
    return text.encode()


_INSERTIONS = (
    b"\x00",
    b"\xff",
    b"\xc3\x28",
    b"\xed\xa0\x80",
    b"{",
    b"}",
    b"[",
    b"]",
    b",",
    b'"',
    b"\\",
    b"\n",
    b"1e999",
    b"NaN",
    b"-",
    b"\xef\xbb\xbf",
)


def mutate_bytes(draw: Draw, raw: bytes, steps: list[str]) -> bytes:
    """One byte-level change: truncation, bit flip, insertion, deletion, duplication,
    or another encoding."""
    n = len(raw)
    op = draw(st.sampled_from(["truncate", "flip", "flip", "insert", "delete", "dup", "encoding"]))
    if n == 0:
        op = "insert"
    k = draw(st.integers(0, max(0, n - 1)))
    if op == "truncate":
        steps.append(f"bytes: truncate to {k} of {n}")
        return raw[:k]
    if op == "flip":
        bit = draw(st.integers(0, 7))
        steps.append(f"bytes: flip bit {bit} of byte {k} of {n}")
        return raw[:k] + bytes([raw[k] ^ (1 << bit)]) + raw[k + 1 :]
    if op == "insert":
        ins = draw(st.sampled_from(_INSERTIONS) | st.binary(min_size=1, max_size=8))
        steps.append(f"bytes: insert {ins!r} at {k} of {n}")
        return raw[:k] + ins + raw[k:]
    m = draw(st.integers(1, 64))
    if op == "delete":
        steps.append(f"bytes: delete {m} at {k} of {n}")
        return raw[:k] + raw[k + m :]
    if op == "dup":
        steps.append(f"bytes: duplicate {m} at {k} of {n}")
        return raw[:k] + raw[k : k + m] + raw[k:]
    how = draw(st.sampled_from(["bom", "utf-16", "latin-1", "crlf", "nul-tail"]))
    steps.append(f"bytes: encoding {how}")
    if how == "bom":
        return b"\xef\xbb\xbf" + raw
    if how == "utf-16":
        return raw.decode("utf-8", errors="replace").encode("utf-16")
    if how == "latin-1":
        return raw[:k] + "é".encode("latin-1") + raw[k:]
    if how == "crlf":
        return raw.replace(b"\n", b"\r\n")
    return raw + b"\x00" * 16


def _load_npz(raw: bytes) -> dict[str, np.ndarray]:
    # An earlier step of the same mutation may have made an object array.
    with np.load(io.BytesIO(raw), allow_pickle=True) as z:
        return {k: z[k] for k in z.files}


_NPZ_VALUES = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320, 0.0, -1.0)
_NPZ_DTYPES = ("float32", "float16", "int64", "int8", "bool", "complex128", "U8", "object")


def mutate_npz(draw: Draw, raw: bytes, steps: list[str]) -> bytes:
    """One change to one array of an .npz: a value, all values, the dtype, the shape,
    or the array itself (dropped, renamed, one more)."""
    arrays = _load_npz(raw)
    if not arrays:  # an earlier step dropped every array
        steps.append("npz: add an array to an empty archive")
        arrays["fuzz"] = np.arange(3.0)
    key = draw(st.sampled_from(sorted(arrays)))
    a = arrays[key]
    op = draw(st.sampled_from(["one", "one", "all", "dtype", "shape", "shape", "drop", "rename"]))
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if op == "drop":
            del arrays[key]
            steps.append(f"npz: drop {key}")
        elif op == "rename":
            arrays[key + "_x"] = arrays.pop(key)
            steps.append(f"npz: rename {key}")
        elif op in ("one", "all") and a.size:
            if a.dtype.kind in "fc":
                value: Any = draw(st.sampled_from(_NPZ_VALUES))
            elif a.dtype.kind in "iu":
                value = draw(st.sampled_from([-1, 0, 2**31 - 1, np.iinfo(a.dtype).max]))
            elif a.dtype.kind == "b":
                value = draw(st.booleans())
            else:
                value = draw(st.sampled_from(["", "x" * 300, "é☃", str(a.flat[0])]))
            b = a.astype(f"U{max(300, a.dtype.itemsize)}") if a.dtype.kind == "U" else a.copy()
            if op == "one":
                i = draw(st.integers(0, a.size - 1))
                b.flat[i] = value
                steps.append(f"npz: {key}{list(a.shape)} entry {i} -> {value!r}")
            else:
                b[...] = value
                steps.append(f"npz: {key}{list(a.shape)} all -> {value!r}")
            arrays[key] = b
        elif op == "dtype":
            dt = draw(st.sampled_from(_NPZ_DTYPES))
            try:
                arrays[key] = a.astype(dt)
            except (TypeError, ValueError):  # strings that are not numbers
                dt = "object"
                arrays[key] = a.astype(dt)
            steps.append(f"npz: {key} {a.dtype} -> {dt}")
        else:
            how = draw(st.sampled_from(["flatten", "add-axis", "transpose", "drop-row", "empty"]))
            how = how if a.ndim else draw(st.sampled_from(["add-axis", "empty"]))
            if how == "flatten":
                b = a.reshape(-1)
            elif how == "add-axis":
                b = a[None]
            elif how == "transpose":
                b = a.T
            elif how == "drop-row":
                b = a[:-1]
            else:
                b = a.reshape(-1)[:0]
            if draw(st.booleans()) and how != "empty":
                b, how = np.concatenate([b, b]) if b.ndim else b, how + "+repeat"
            arrays[key] = b
            steps.append(f"npz: {key}{list(a.shape)} shape {how} -> {list(b.shape)}")
    out = io.BytesIO()
    np.savez(out, **arrays)
    return out.getvalue()


_OBJ_NUMBERS = (
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "1e999",
    "0",
    "-0",
    "99999999999999999999",
    "abc",
    "",
    "1/2/3",
    "0x10",
    "1_000",
)
_OBJ_LINES = (
    "v 1 2",
    "v",
    "f 1 2",
    "f",
    "f 1 1 1",
    "f 0 1 2",
    "f -99 1 2",
    "f 1/1/1 2//2 3/3",
    "o",
    "g grp",
    "vt 0 0",
    "vn 0 0 1",
    "mtllib nothing.mtl",
    "usemtl x",
    "# comment",
    "s off",
    "l 1 2",
    "v 1e308 1e308 1e308",
    "f -1 -2 -3",
    "\x00",
    "v 1 2 3 4 5",
    "v " + "1 " * 20000,
    "f " + "1 2 3 " * 5000,
)


def mutate_obj(draw: Draw, raw: bytes, steps: list[str]) -> bytes:
    """One change to an OBJ's text: a number, a face index, a line, or the geometry."""
    lines = raw.decode("utf-8", errors="replace").split("\n")
    op = draw(st.sampled_from(["number", "number", "face", "line", "line", "geometry"]))
    if op == "number":
        spots = [
            (i, j)
            for i, ln in enumerate(lines)
            for j, tok in enumerate(ln.split())
            if j and ln.split()[0] in ("v", "vt", "vn")
        ]
        if spots:
            i, j = spots[draw(st.integers(0, len(spots) - 1))]
            toks = lines[i].split()
            new = draw(st.sampled_from(_OBJ_NUMBERS))
            steps.append(f"obj: line {i + 1} token {j} {toks[j]!r} -> {new!r}")
            toks[j] = new
            lines[i] = " ".join(toks)
            return "\n".join(lines).encode()
        op = "line"
    if op == "face":
        spots = [
            (i, j)
            for i, ln in enumerate(lines)
            for j, _ in enumerate(ln.split())
            if j and ln.split()[0] == "f"
        ]
        if spots:
            i, j = spots[draw(st.integers(0, len(spots) - 1))]
            toks = lines[i].split()
            nv = sum(1 for ln in lines if ln.startswith("v "))
            new = str(draw(st.sampled_from([0, -1, -nv, -nv - 1, nv, nv + 1, 2**31, 2**63])))
            if "/" in toks[j] and draw(st.booleans()):
                new = new + toks[j][toks[j].index("/") :]
            steps.append(f"obj: line {i + 1} face index {toks[j]!r} -> {new!r}")
            toks[j] = new
            lines[i] = " ".join(toks)
            return "\n".join(lines).encode()
        op = "line"
    if op == "line":
        i = draw(st.integers(0, max(0, len(lines) - 1)))
        how = draw(st.sampled_from(["delete", "duplicate", "swap", "insert", "insert"]))
        if how == "delete" and lines:
            steps.append(f"obj: delete line {i + 1} {lines[i][:30]!r}")
            del lines[i]
        elif how == "duplicate" and lines:
            steps.append(f"obj: duplicate line {i + 1}")
            lines.insert(i, lines[i])
        elif how == "swap" and len(lines) > 1:
            j = draw(st.integers(0, len(lines) - 1))
            steps.append(f"obj: swap lines {i + 1} and {j + 1}")
            lines[i], lines[j] = lines[j], lines[i]
        else:
            new = draw(st.sampled_from(_OBJ_LINES))
            steps.append(f"obj: insert line {new[:30]!r} before line {i + 1}")
            lines.insert(i, new)
        return "\n".join(lines).encode()
    how = draw(st.sampled_from(["scale-1e-9", "scale-1e9", "scale-1e150", "scale-1e-150",
                                "flat-z", "point", "mirror-x"]))  # fmt: skip
    steps.append(f"obj: geometry {how}")
    out = []
    for ln in lines:
        toks = ln.split()
        if toks[:1] == ["v"] and len(toks) >= 4:
            try:
                x, y, z = (float(t) for t in toks[1:4])
            except ValueError:  # an earlier step made it no number: leave it so
                out.append(ln)
                continue
            x, y, z = {
                "scale-1e-9": (x * 1e-9, y * 1e-9, z * 1e-9),
                "scale-1e9": (x * 1e9, y * 1e9, z * 1e9),
                "scale-1e150": (x * 1e150, y * 1e150, z * 1e150),
                "scale-1e-150": (x * 1e-150, y * 1e-150, z * 1e-150),
                "flat-z": (x, y, 0.0),
                "point": (0.0, 0.0, 0.0),
                "mirror-x": (-x, y, z),
            }[how]
            ln = f"v {x!r} {y!r} {z!r}"
        out.append(ln)
    return "\n".join(out).encode()


def _write_fresh(path: Path, data: bytes) -> None:
    """Write ``data`` at ``path`` as a new file: never through a hard link to a pristine
    base file."""
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)
    path.write_bytes(data)


def mutate_file(
    draw: Draw, path: Path, fmt: str, steps: list[str], label: str | None = None
) -> None:
    """Mutate the file at ``path`` in place (a new file; ``fmt`` json, npz or obj):
    structure-aware, byte-level, both, or the file itself (missing, a directory, empty,
    a symlink loop)."""
    layer = draw(st.sampled_from(["structure"] * 5 + ["bytes"] * 3 + ["both", "file"]))
    raw = path.read_bytes()
    name = label or path.name
    first = len(steps)
    if layer == "file":
        how = draw(st.sampled_from(["missing", "directory", "empty", "symlink-loop"]))
        steps.append(f"{name}: {how}")
        path.unlink()
        if how == "directory":
            path.mkdir()
        elif how == "empty":
            path.write_bytes(b"")
        elif how == "symlink-loop":
            path.symlink_to(path.name)
        return
    data = raw
    if layer in ("structure", "both"):
        for _ in range(draw(st.sampled_from([1, 1, 1, 2, 3]))):
            if fmt == "json":
                doc = mutate_json_doc(draw, json.loads(data), steps)
                data = dump_json(draw, doc)
            elif fmt == "npz":
                data = mutate_npz(draw, data, steps)
            else:
                data = mutate_obj(draw, data, steps)
    if layer in ("bytes", "both"):
        data = mutate_bytes(draw, data, steps)
    steps[first:] = [f"{name}: {s}" for s in steps[first:]]
    _write_fresh(path, data)


# == the example's folder: snapshots and strict JSON =====================================

_BIG_DIGESTS: dict[tuple[int, int, int], str] = {}


def _digest(path: Path, st_: os.stat_result) -> str:
    # Hard-linked pristine files (models, dataset samples) are hashed once per inode.
    key = (st_.st_ino, st_.st_size, st_.st_mtime_ns)
    if st_.st_size > 1 << 20 and key in _BIG_DIGESTS:
        return _BIG_DIGESTS[key]
    digest = hashlib.sha1(path.read_bytes()).hexdigest()
    if st_.st_size > 1 << 20:
        _BIG_DIGESTS[key] = digest
    return digest


def snapshot(root: Path) -> dict[str, str]:
    """Every entry under ``root``: files by content, directories and symlinks by kind."""
    out: dict[str, str] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = f"link:{os.readlink(p)}"
            elif p.is_dir():
                out[rel] = "dir"
            else:
                out[rel] = _digest(p, p.stat())
    return out


def _changed(before: dict[str, str], after: dict[str, str]) -> list[str]:
    return sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))


def _no_constant(token: str) -> Any:
    raise ValueError(f"non-standard JSON constant {token}")


def strict_json(text: str) -> Any:
    """Parse JSON as other programs do: NaN and Infinity are errors."""
    return json.loads(text, parse_constant=_no_constant)


def _finite_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


# == the campaign: run, classify, count, report ==========================================


class ExampleTimeout(BaseException):
    """The child of a run did not end in time (a BaseException: nothing swallows it)."""


@dataclass
class Outcome:
    """What one run of a command did, as a user would see it."""

    returncode: int | None  # None: it did not exit (an exception, a hang, a crash)
    stdout: str = ""
    stderr: str = ""
    warnings: list[str] = field(default_factory=list)  # one stderr line each, for a user
    exception: dict[str, str] | None = None  # type, site, traceback of what escaped main
    hang: str | None = None  # where it was when TIMEOUT_S ran out
    crash: str | None = None  # the signal or exit, and where
    listed: str | None = None  # a refusal reported in the result (a dataset's failures)


_MAINS = {"onboard": "onboard.cli", "sim-hw": "sim_hw.cli"}
_FRAME = re.compile(r'File "([^"]+)", line (\d+) in (\S+)')


def _relpath(path: str) -> str:
    return os.path.relpath(path, REPO) if path.startswith(str(REPO)) else path


def _fault_site(dump: str) -> str:
    """The innermost onboard/sim_hw frame of a faulthandler dump (innermost first)."""
    frames = _FRAME.findall(dump)
    ours = [f for f in frames if "/onboard/" in f[0] or "/sim_hw/" in f[0]]
    if not frames:
        return "unknown"
    path, line, name = (ours or frames)[0]
    return f"{_relpath(path)}:{line} {name}"


Main = Callable[[list[str]], Any]


def _child(prog: str | Main, argv: list[str], io_dir: Path, timeout_s: float) -> None:
    """The forked child: run ``main(argv)`` with stdout and stderr at their file
    descriptors in files, a memory limit, and a faulthandler that dumps where the run is
    and exits if it hangs in C (no signal reaches Python code there) or crashes."""
    import faulthandler
    import importlib

    out = os.open(io_dir / "stdout", os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    err = os.open(io_dir / "stderr", os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(out, 1)
    os.dup2(err, 2)
    sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), write_through=True)
    sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), write_through=True)
    fault = open(io_dir / "fault", "w")  # noqa: SIM115 -- held until os._exit
    faulthandler.enable(file=fault)
    faulthandler.dump_traceback_later(timeout_s, exit=True, file=fault)
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # a crash leaves no core file
    with contextlib.suppress(ValueError, OSError):
        limit = resource.getrlimit(resource.RLIMIT_AS)[1]
        resource.setrlimit(resource.RLIMIT_AS, (_address_space() + MEMORY_HEADROOM_BYTES, limit))
    record: dict[str, Any] = {}
    shown: list[str] = []

    def show(message: Any, category: type, filename: str, lineno: int, *rest: Any) -> None:
        # Where in onboard/sim_hw the warning came from (numpy names its own line).
        ours = [
            f
            for f in traceback.extract_stack()
            if "/onboard/" in f.filename or "/sim_hw/" in f.filename
        ]
        where = f"{_relpath(ours[-1].filename)}:{ours[-1].lineno}" if ours else _relpath(filename)
        shown.append(f"{category.__name__}: {message} (from {where})")

    with warnings.catch_warnings():
        warnings.showwarning = show
        # The filters of a fresh interpreter: what a user's process would print.
        warnings.resetwarnings()
        warnings.simplefilter("default")
        for quiet in (DeprecationWarning, PendingDeprecationWarning, ImportWarning):
            warnings.simplefilter("ignore", quiet)
        warnings.simplefilter("ignore", ResourceWarning)
        try:
            main = importlib.import_module(_MAINS[prog]).main if isinstance(prog, str) else prog
            try:
                status = main(argv)
            except SystemExit as exc:  # argparse's exits, as the process would exit
                code = exc.code
                status = code if isinstance(code, int) or code is None else 1
                if not (isinstance(code, int) or code is None):
                    sys.stderr.write(f"{code}\n")
            record["returncode"] = int(status or 0)
        except BaseException as exc:  # the property: nothing escapes main
            record["exception"] = {
                "type": type(exc).__name__,
                "site": _site(exc),
                "traceback": traceback.format_exc(),
            }
    faulthandler.cancel_dump_traceback_later()
    record["warnings"] = shown
    sys.stdout.flush()
    sys.stderr.flush()
    (io_dir / "result.json").write_text(json.dumps(record))


def run_isolated(
    prog: str | Main, argv: list[str], io_dir: Path, *, timeout_s: float = TIMEOUT_S
) -> Outcome:
    """``prog``'s ``main(argv)`` (``onboard``, ``sim-hw``, or a function) in a forked copy
    of this process: the real entry point with every module already imported (a fork
    costs ~10 ms), whose hang or crash in C is reported instead of ending the test run."""
    for name in ("stdout", "stderr", "fault", "result.json"):
        (io_dir / name).unlink(missing_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            _child(prog, argv, io_dir, timeout_s)
        finally:
            os._exit(0)
    status = _wait(pid, timeout_s + 30.0)

    def read(name: str) -> str:
        p = io_dir / name
        return p.read_text(errors="replace") if p.exists() else ""

    fault = read("fault")
    out = Outcome(None, read("stdout"), read("stderr"))
    if status is None:
        out.hang = "killed after the hard timeout: " + _fault_site(fault)
    elif os.WIFSIGNALED(status):
        out.crash = f"signal {os.WTERMSIG(status)} at {_fault_site(fault)}"
    elif (io_dir / "result.json").exists():
        record = json.loads(read("result.json"))
        out.returncode = record.get("returncode")
        out.exception = record.get("exception")
        out.warnings = record.get("warnings", [])
    elif "Timeout" in fault:
        out.hang = _fault_site(fault)
    else:
        out.crash = f"exit {os.WEXITSTATUS(status)} without a result at {_fault_site(fault)}"
    if out.hang or out.crash:
        out.stderr += "\n" + fault
    return out


def _wait(pid: int, timeout_s: float = TIMEOUT_S + 30.0) -> int | None:
    """The child's wait status, or None when it had to be killed (its faulthandler
    should have ended it at TIMEOUT_S; this is the backstop)."""
    if threading.current_thread() is not threading.main_thread():
        return os.waitpid(pid, 0)[1]

    def expire(signum: int, frame: Any) -> None:
        raise ExampleTimeout

    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        return os.waitpid(pid, 0)[1]
    except ExampleTimeout:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        return None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def in_child(func: Callable[[], Any], io_dir: Path) -> Any:
    """``func()`` (JSON-able) computed in a forked child, None if it raises, hangs or
    crashes: the suite's own reading of a mutant (to make a plan or a spec that fits
    it) must not take this process down with it."""
    result = io_dir / "helper.json"
    result.unlink(missing_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            import faulthandler

            faulthandler.dump_traceback_later(TIMEOUT_S, exit=True, file=open(os.devnull, "w"))  # noqa: SIM115
            with contextlib.suppress(ValueError, OSError):
                limit = resource.getrlimit(resource.RLIMIT_AS)[1]
                resource.setrlimit(
                    resource.RLIMIT_AS, (_address_space() + MEMORY_HEADROOM_BYTES, limit)
                )
            with warnings.catch_warnings(), _quiet():
                warnings.simplefilter("ignore")
                result.write_text(json.dumps({"value": func()}))
        finally:
            os._exit(0)
    _wait(pid)
    return json.loads(result.read_text())["value"] if result.exists() else None


@dataclass
class Example:
    """One mutant and how to judge its run."""

    entry: str  # the entry point, e.g. "plan" or "execute"
    root: Path  # the example's folder: every file of the run lives here
    target: Path  # the mutated file or folder (what an error must name)
    argv: list[str]
    steps: list[str] = field(default_factory=list)
    subjects: list[Path] = field(default_factory=list)  # other paths an error may name
    outputs: tuple[str, ...] = ()  # relative paths (prefixes) the run may write on success
    check: Callable[[Any, Example], str | None] | None = None  # a successful run's result
    ok_codes: tuple[int, ...] = (0,)  # exit statuses of a run that did its job
    main: Main | None = None  # instead of argv[0]'s main (a harness step, then it)
    scratch: tuple[str, ...] = ()  # files the harness itself writes during the run
    memory_bytes: bytes | None = None  # --remember: the file before the run


def _site(exc: BaseException) -> str:
    """Where an exception was raised: the innermost frame in onboard/ or sim_hw/."""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "/onboard/" in f.filename or "/sim_hw/" in f.filename]
    ours = [f for f in ours if "/tests/" not in f.filename and "site-packages" not in f.filename]
    frame = ours[-1] if ours else frames[-1]
    return f"{_relpath(frame.filename)}:{frame.lineno} {frame.name}: {type(exc).__name__}"


def _normalise(text: str, ex: Example) -> str:
    """A message with the example's paths and numbers blanked, to group alike ones."""
    text = text.replace(str(ex.root), "<EX>")
    text = re.sub(r"'[^']*'", "'…'", text)
    text = re.sub(r"-?\d+(\.\d+)?(e[-+]?\d+)?", "N", text)
    return text[:140]


@dataclass
class Finding:
    category: str
    entry: str
    key: str
    count: int = 0
    steps: list[str] = field(default_factory=list)
    detail: str = ""
    input_file: str = ""


_VIOLATIONS = (
    "traceback",
    "hang",
    "crash",
    "bad-message",
    "changed-input",
    "bad-result",
    "bad-exit",
)


class Campaign:
    """Runs the examples of one file kind and keeps the counts and the findings."""

    def __init__(self, kind: str, work: Path, report_dir: str | None = REPORT_DIR) -> None:
        self.kind = kind
        self.work = work
        self.report_dir = report_dir
        self.io_dir = work / "io"  # the runs' stdout, stderr and result: not an input
        self.io_dir.mkdir()
        self.n = 0
        self.counts: dict[str, int] = dict.fromkeys(("accepted", "refused", *_VIOLATIONS), 0)
        self.by_entry: dict[str, dict[str, float]] = {}
        self.findings: dict[tuple[str, str], Finding] = {}
        self.t0 = time.perf_counter()
        self._roots = 0
        self.make_s = 0.0  # building the mutants (the rest is running and judging them)
        self.refusals: dict[str, dict[str, int]] = {}  # per entry: what the errors said

    def new_root(self) -> Path:
        self._roots += 1
        root = self.work / f"ex{self._roots:05d}"
        root.mkdir()
        return root

    # -- running ------------------------------------------------------------------------
    def run(self, ex: Example) -> str:
        """Run one example, classify it, count it; its outcome ("accepted", "refused" or
        the first violation)."""
        before = snapshot(ex.root)
        t0 = time.perf_counter()
        prog, *argv = ex.argv
        result = run_isolated(ex.main or prog, argv, self.io_dir)
        elapsed = time.perf_counter() - t0
        after = snapshot(ex.root)
        self.n += 1
        problems = self._judge(ex, result, before, after)
        outcome = (
            problems[0][0]
            if problems
            else (
                "accepted" if result.returncode in ex.ok_codes and not result.listed else "refused"
            )
        )
        stats = self.by_entry.setdefault(ex.entry, {"examples": 0, "seconds": 0.0})
        stats["examples"] += 1
        stats["seconds"] += elapsed
        stats[outcome] = stats.get(outcome, 0) + 1
        for category in {c for c, _, _ in problems} or {outcome}:
            self.counts[category] += 1
        for category, key, detail in problems:
            self._record(ex, category, key, detail)
        if outcome == "refused":
            said = self.refusals.setdefault(ex.entry, {})
            said_text = result.listed or result.stderr.strip().split(": error: ", 1)[-1]
            key = _normalise(said_text, ex)
            said[key] = said.get(key, 0) + 1
        shutil.rmtree(ex.root, ignore_errors=True)
        return outcome

    def _judge(
        self, ex: Example, r: Outcome, before: dict[str, str], after: dict[str, str]
    ) -> list[tuple[str, str, str]]:
        """The example's violations as (category, dedup key, detail)."""
        # faulthandler lists the innermost frame first.
        if r.hang:
            return [("hang", r.hang, _head_frames(r.stderr))]
        if r.crash:
            return [("crash", r.crash, _head_frames(r.stderr))]
        if r.exception is not None:
            e = r.exception
            return [("traceback", e["site"], _tail(e["traceback"]))]
        problems = []
        if "Traceback" in r.stderr:
            last = r.stderr.strip().splitlines()[-1]
            problems.append(("traceback", "stderr: " + _normalise(last, ex), _tail(r.stderr)))
        changed = [c for c in _changed(before, after) if c not in ex.scratch]
        if r.returncode == 2:
            problems += self._judge_refusal(ex, r)
            if changed:
                what = ", ".join(changed[:3])
                key = "on refusal: " + _normalise(what, ex)
                problems.append(("changed-input", key, f"changed: {what}; {r.stderr.strip()}"))
        elif r.returncode in ex.ok_codes:
            stray = [c for c in changed if not c.startswith(ex.outputs)] if ex.outputs else changed
            if stray:
                what = ", ".join(stray[:3])
                problems.append(("changed-input", "on success: " + _normalise(what, ex), what))
            why = ex.check(r, ex) if ex.check else None
            if why and why.startswith("refused: "):
                r.listed = why.removeprefix("refused: ")
            elif why:
                problems.append(("bad-result", _normalise(why, ex), why[:500]))
        else:
            last = (r.stderr.strip().splitlines() or [""])[-1]
            problems.append(("bad-exit", f"exit {r.returncode}: " + _normalise(last, ex), last))
        return problems

    def _judge_refusal(self, ex: Example, r: Outcome) -> list[tuple[str, str, str]]:
        # In a real process each warning is one more stderr line.
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()] + r.warnings
        prog = ex.argv[0]
        errors = [ln for ln in lines if ln.startswith(f"{prog}: error: ")]
        names = [str(ex.target), *map(str, ex.subjects)]
        if r.warnings:
            key = "a warning beside the error: " + _normalise(r.warnings[0], ex)
            return [("bad-message", key, "\n".join(lines)[:800])]
        if len(lines) != 1 or len(errors) != 1:
            return [("bad-message", f"{len(lines)} stderr lines: " + _normalise(
                " | ".join(lines)[:200], ex), "\n".join(lines)[:800])]  # fmt: skip
        if not any(n in errors[0] for n in names):
            return [("bad-message", "names no input file: " + _normalise(errors[0], ex),
                     errors[0])]  # fmt: skip
        if r.stdout.strip():
            return [("bad-message", "stdout on refusal", r.stdout[:300])]
        return []

    def _record(self, ex: Example, category: str, key: str, detail: str) -> None:
        f = self.findings.setdefault((category, key), Finding(category, ex.entry, key))
        f.count += 1
        if not f.steps or len(" ".join(ex.steps)) < len(" ".join(f.steps)):
            f.steps, f.detail, f.entry = list(ex.steps), detail, ex.entry
            f.input_file = self._keep_input(ex, f)

    def _keep_input(self, ex: Example, f: Finding) -> str:
        """Copy the mutated input of a finding's shortest example for reproduction."""
        if self.report_dir is None or not (ex.target.is_file() or ex.target.is_dir()):
            return ""
        keep = Path(self.report_dir) / "inputs" / f"{self.kind}-{abs(hash(f.key)) % 10**8:08d}"
        shutil.rmtree(keep, ignore_errors=True)
        keep.mkdir(parents=True, exist_ok=True)
        dst = keep / ex.target.name
        if ex.target.is_dir():
            shutil.copytree(ex.target, dst, symlinks=True)
        else:
            shutil.copyfile(ex.target, dst)
        return str(dst)

    # -- baseline and report ------------------------------------------------------------
    def baseline(self, ex: Example) -> None:
        """An unmutated example must be accepted, or the fuzzing tests nothing. It runs
        in this process first, so that every module the command imports and every cache
        it fills is there for the forked runs."""
        with contextlib.suppress(Exception):
            _main(*ex.argv)
        for name in ex.outputs:
            p = ex.root / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists() and name != "memory.json":
                p.unlink()
        outcome = self.run(ex)
        assert outcome == "accepted", (
            f"{self.kind}/{ex.entry}: the unmutated input is not accepted ({outcome}): "
            + "; ".join(f"{f.category} {f.key}: {f.detail}" for f in self.findings.values())
        )
        self.n = 0
        self.counts = dict.fromkeys(self.counts, 0)
        self.by_entry = {}
        self.refusals = {}
        self.make_s = 0.0
        self.t0 = time.perf_counter()

    def report(self) -> dict[str, Any]:
        elapsed = time.perf_counter() - self.t0
        by_entry = {
            e: {**s, "rate_per_s": round(s["examples"] / s["seconds"], 2) if s["seconds"] else None}
            for e, s in self.by_entry.items()
        }
        return {
            "kind": self.kind,
            "examples": self.n,
            **self.counts,
            "elapsed_s": round(elapsed, 2),
            "make_s": round(self.make_s, 2),
            "rate_per_s": round(self.n / elapsed, 2) if elapsed else None,
            "by_entry": by_entry,
            "findings": [f.__dict__ for f in self.findings.values()],
            "refusals": {
                e: dict(sorted(said.items(), key=lambda kv: -kv[1])[:40])
                for e, said in self.refusals.items()
            },
        }

    def finish(self) -> None:
        doc = self.report()
        if self.report_dir is not None:
            Path(self.report_dir).mkdir(parents=True, exist_ok=True)
            (Path(self.report_dir) / f"{self.kind}.json").write_text(json.dumps(doc, indent=1))
        bad = [f for f in self.findings.values() if f.category in _VIOLATIONS]
        assert not bad, f"{self.kind}: {len(bad)} distinct failures in {self.n} examples\n" + (
            "\n".join(
                f"- {f.category} [{f.entry}] {f.key} (x{f.count})\n    mutation: "
                + " ; ".join(f.steps)
                + "\n    "
                + f.detail.strip().replace("\n", "\n    ")[-600:]
                for f in bad
            )
        )


def _head_frames(text: str, n: int = 8) -> str:
    """The innermost frames of a faulthandler dump (it lists them first)."""
    lines = text[text.find("Thread ") :].splitlines() if "Thread " in text else text.splitlines()
    return "\n".join(lines[: n + 1])


def _tail(text: str, n: int = 6) -> str:
    return "\n".join(text.strip().splitlines()[-n:])


def _address_space() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


# == checks of a successful run ==========================================================


def _json_doc(r: Any) -> tuple[Any, str | None]:
    try:
        return strict_json(r.stdout), None
    except ValueError as exc:
        return None, f"stdout is not one strict JSON document ({exc})"[:300]


def check_plan(r: Any, ex: Example) -> str | None:
    """One plan document: this format version, actions, finite utilities; --out the same."""
    doc, why = _json_doc(r)
    if why:
        return why
    if not isinstance(doc, dict) or doc.get("format_version") != _plan_version():
        return f"the plan document has no format_version {_plan_version()}"
    if not isinstance(doc.get("actions"), list) or not isinstance(doc.get("scenario"), str):
        return "the plan document has no list of actions or no scenario"
    for k in ("initial_utility", "predicted_utility", "resources_used_m"):
        if not _finite_number(doc.get(k)):
            return f"the plan's {k} is {doc.get(k)!r}"
    out = ex.root / "plan-out.json"
    if "--out" in ex.argv:
        try:
            if strict_json(out.read_text()) != doc:
                return "--out holds another document than stdout"
        except (OSError, ValueError) as exc:
            return f"--out is not a complete plan ({type(exc).__name__})"
    return None


def check_execution(r: Any, ex: Example) -> str | None:
    doc, why = _json_doc(r)
    if why:
        return why
    if not isinstance(doc, dict) or not isinstance(doc.get("pushes"), list):
        return "the execution report has no list of pushes"
    for k in ("initial_utility", "achieved_utility"):
        if not _finite_number(doc.get(k)):
            return f"the execution's {k} is {doc.get(k)!r}"
    return None


def _memory_ids(path: Path, io_dir: Path) -> list[str] | str:
    """The ids the memory file holds, or why it does not load."""

    def ids() -> list[str] | str:
        from onboard.obstruction.experience import ExperienceMemory

        try:
            return [m.memory_id for m in ExperienceMemory.load(path)]
        except Exception as exc:
            return f"{type(exc).__name__}: {exc}"

    found = in_child(ids, io_dir)
    return "it hangs or crashes the reader" if found is None else found


def check_remembering(r: Any, ex: Example) -> str | None:
    """The plan, and the --remember file: its held memories first, then what the plan
    remembered; untouched when it remembered nothing."""
    why = check_plan(r, ex)
    if why:
        return why
    doc = strict_json(r.stdout)
    remembered = doc.get("remembered") or []
    path = ex.target if ex.target.suffix == ".json" else ex.root / "new-memory.json"
    io_dir = ex.root.parent / "io"
    now = _memory_ids(path, io_dir)
    if isinstance(now, str):
        return f"the --remember file does not load after the run ({now})"
    held: list[str] | str = []
    if ex.memory_bytes is not None:  # what it held: the file as it was, read alike
        (io_dir / "memory-before.json").write_bytes(ex.memory_bytes)
        held = _memory_ids(io_dir / "memory-before.json", io_dir)
        if isinstance(held, str):
            return f"a memory file that does not load was remembered into ({held})"
    if now != [*held, *remembered]:
        return f"the --remember file holds {len(now)} memories, not {len(held)} + {remembered}"
    if not remembered and ex.memory_bytes not in (None, path.read_bytes()):
        return "the --remember file was rewritten although the plan remembered nothing"
    return None


def check_fit(r: Any, ex: Example) -> str | None:
    from onboard.recall.model import load_model

    doc, why = _json_doc(r)
    if why:
        return why
    if not isinstance(doc, dict) or not isinstance(doc.get("n_objects"), int):
        return "the model card has no n_objects"

    def loads() -> str | None:
        try:
            model = load_model(ex.root / "model-out")
        except Exception as exc:
            return f"the written model does not load ({type(exc).__name__}: {exc})"
        if not (np.isfinite(model.components).all() and np.isfinite(model.rrvs).all()):
            return "the written model holds non-finite numbers"
        return "ok"

    why = in_child(loads, ex.root.parent / "io")
    return None if why == "ok" else why or "the written model hangs or crashes load_model"


_INTERNAL = re.compile(r"^[A-Z]\w*(Error|Exception|Warning)\b")


def check_dataset(r: Any, ex: Example) -> str | None:
    """The generator's report, a complete manifest, and failures that are the product's
    own errors naming the object (not an internal exception turned into a failure)."""
    doc, why = _json_doc(r)
    if why:
        return why
    if not isinstance(doc, dict) or not isinstance(doc.get("failures"), list):
        return "the dataset report has no list of failures"
    try:
        manifest = strict_json((ex.root / "ds" / "manifest.json").read_text())
    except (OSError, ValueError) as exc:
        return f"the manifest is not complete after the run ({type(exc).__name__})"
    if manifest.get("format_version") != 1 or not isinstance(manifest.get("objects"), list):
        return "the manifest after the run is not a dataset manifest"
    listed = None
    for f in doc["failures"]:
        error = str(f.get("error", ""))
        if _INTERNAL.match(error):
            return f"an internal error reported as an object failure: {error[:200]}"
        if f.get("stage") == "load" and str(ex.target) not in error:
            return f"a load failure that does not name the file: {error[:200]}"
        oid = str(f.get("object_id"))
        if oid == str(ex.target) or oid.startswith("user-") or str(ex.target) in error:
            listed = error
    # The --obj refused and listed as a failure, the run carrying on: a refusal.
    return f"refused: {listed}" if listed else None


# == base files, built once per session (per xdist worker) ===============================


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        yield


def _main(program: str, *argv: str) -> int:
    import onboard.cli
    import sim_hw.cli

    main = {"onboard": onboard.cli.main, "sim-hw": sim_hw.cli.main}[program]
    with _quiet():
        return main(list(argv))


_PLAN_ARGS = ("--iterations", "1", "--budget-s", "5", "--json")
_DATASET_ARGS = ("--set", "primitive", "--objects", "1", "--timestep-s", "0.05")
_DATASET_ARGS += ("--no-csv", "--no-mcap", "--quiet", "--json")
_SCENES = ("one-box", "ball", "box-and-mug")
# `sim-hw execute` exits 1 when the way is still blocked, `sim-hw dataset` when no object
# of the folder is finished: results, each with its JSON report.
_RESULT_CODES = (0, 1)


def _plan_version() -> int:
    from onboard.obstruction.plan import PLAN_FORMAT_VERSION

    return PLAN_FORMAT_VERSION


def _empty_plan_for(scene: Path, io_dir: Path) -> bytes | None:
    """A plan of no pushes made for the scene in the file (its name and fingerprint, as
    `onboard plan --out` writes them), None when the scene does not read."""
    from onboard.obstruction.plan import read_scene  # imported once, here, not per child

    def plan() -> dict[str, Any] | None:
        try:
            s = read_scene(scene)
        except Exception:
            return None
        doc = {"format_version": _plan_version(), "scenario": s.name, "actions": []}
        return doc | {"scene_sha256": s.fingerprint()}

    doc = in_child(plan, io_dir)
    return None if doc is None else json.dumps(doc).encode()


@pytest.fixture(scope="session")
def scene_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The shipped scenario files, an object-free scene (nothing to probe) and the
    plans of zero actions made for them."""
    root = tmp_path_factory.mktemp("fuzz-scenes")
    out = {}
    for name in _SCENES:
        out[name] = root / f"{name}.json"
        shutil.copyfile(REPO / "models" / "scenarios" / f"{name}.json", out[name])
        out[f"{name}-plan0"] = root / f"{name}-plan0.json"
        plan = _empty_plan_for(out[name], root)
        assert plan is not None, f"the shipped scenario {name} does not read"
        out[f"{name}-plan0"].write_bytes(plan)
    scene = json.loads(out["one-box"].read_text())["scene"]
    scene.update(name="empty", objects=[])
    out["empty"] = root / "empty.json"
    out["empty"].write_text(json.dumps(scene, indent=1))
    return out


@pytest.fixture(scope="session")
def plan_files(scene_files: dict[str, Path], tmp_path_factory: pytest.TempPathFactory):
    """A plan of one push written by `onboard plan --out`, and the same with none."""
    root = tmp_path_factory.mktemp("fuzz-plans")
    one = root / "plan1.json"
    status = _main("onboard", "plan", "--scenario", "one-box", *_PLAN_ARGS, "--out", str(one))
    assert status == 0 and json.loads(one.read_text())["actions"]
    doc = json.loads(one.read_text())
    doc["actions"] = []
    (root / "plan0.json").write_text(json.dumps(doc, indent=1) + "\n")
    return {"plan1": one, "plan0": root / "plan0.json"}


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fuzz-model") / "models"
    root.mkdir()
    for name in ("manifest.json", "pca_basis.npz", "object_memory.npz"):
        shutil.copyfile(REPO / "models" / name, root / name)
    return root


@pytest.fixture(scope="session")
def memory_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The seed memory and a memory of one of its scenes."""
    root = tmp_path_factory.mktemp("fuzz-memory")
    seed = json.loads((REPO / "models" / "experience.json").read_text())
    out = {"seed": root / "seed.json", "small": root / "small.json"}
    out["seed"].write_text(json.dumps(seed))
    seed["memories"] = seed["memories"][:1]
    out["small"].write_text(json.dumps(seed))
    return out


@pytest.fixture(scope="session")
def fit_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The smallest dataset `recall fit` takes: 6 objects (its card needs more than 5) of
    a 2-run protocol."""
    from onboard.protocol import ProtocolConfig
    from sim_hw.dataset import generate

    fit = tmp_path_factory.mktemp("fuzz-datasets") / "fit"
    small = ProtocolConfig(down_faces=(0,), out_faces=(0, 1), offsets=(0.0,))
    generate("primitive", fit, n_objects=6, config=small, csv=False, mcap=False, progress=False)
    return fit


@pytest.fixture(scope="session")
def resume_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """1 object made by the same `sim-hw dataset` command line the fuzzing resumes (its
    physics timestep coarse, to keep a redone object ~1.5 s)."""
    resume = tmp_path_factory.mktemp("fuzz-datasets") / "resume"
    assert _main("sim-hw", "dataset", *_DATASET_ARGS, "--out", str(resume)) == 0
    return resume


_CUBE_OBJ = """# a 6 cm cube: quads, outward faces
v 0 0 0
v 0.06 0 0
v 0.06 0.06 0
v 0 0.06 0
v 0 0 0.06
v 0.06 0 0.06
v 0.06 0.06 0.06
v 0 0.06 0.06
f 1 4 3 2
f 5 6 7 8
f 1 2 6 5
f 2 3 7 6
f 3 4 8 7
f 4 1 5 8
"""
_PRISM_OBJ = """# two groups (two convex hulls for PyBullet), texture and normal indices
mtllib none.mtl
o wedge
v 0 0 0
v 0.08 0 0
v 0 0.05 0
v 0 0 0.04
v 0.08 0 0.04
v 0 0.05 0.04
vt 0 0
vt 1 0
vt 0 1
vn 0 0 -1
vn 0 0 1
f 1/1/1 3/3/1 2/2/1
f 4/1/2 5/2/2 6/3/2
f 1//1 2//1 5//1 4//1
f 2 3 6 5
f 3 1 4 6
g block
v 0.1 0 0
v 0.14 0 0
v 0.14 0.04 0
v 0.1 0.04 0
v 0.1 0 0.04
v 0.14 0 0.04
v 0.14 0.04 0.04
v 0.1 0.04 0.04
f -8 -5 -6 -7
f -4 -3 -2 -1
f -8 -7 -3 -4
f -7 -6 -2 -3
f -6 -5 -1 -2
f -5 -8 -4 -1
"""


@pytest.fixture(scope="session")
def obj_files(scene_files: dict[str, Path], tmp_path_factory: pytest.TempPathFactory):
    """Two OBJ meshes and, for each, the one-box scene with the mesh in the box's place
    (its spec made from the unmutated file; the path is the example's copy)."""
    from onboard.objects import import_obj
    from onboard.obstruction.world import resting_pose

    root = tmp_path_factory.mktemp("fuzz-obj")
    out: dict[str, Any] = {}
    for name, text in (("cube", _CUBE_OBJ), ("prism", _PRISM_OBJ)):
        path = root / f"{name}.obj"
        path.write_text(text)
        doc = json.loads(scene_files["one-box"].read_text())
        scene = doc["scene"]
        x_m, y_m = scene["objects"][0]["position_m"][:2]
        placed = resting_pose(import_obj(path), x_m, y_m).to_dict()
        scene["objects"] = [placed]
        scene["name"] = f"obj-{name}"
        out[name] = path
        out[f"{name}-scene"] = json.dumps(scene)
        out[f"{name}-xy"] = (x_m, y_m)
    return out


def _placed_mesh(mesh: Path, xy_m: tuple[float, float]) -> dict[str, Any]:
    """The scene object a user would make from the (mutated) mesh with import_obj."""
    from onboard.objects import import_obj
    from onboard.obstruction.world import resting_pose

    return resting_pose(import_obj(mesh), *xy_m).to_dict()


def _link_tree(src: Path, dst: Path) -> None:
    """``dst`` a copy of ``src`` whose files are hard links (cheap for big arrays); the
    mutation writes new files, and the snapshot catches a run writing through one."""
    shutil.copytree(src, dst, copy_function=os.link)


# == the fuzzing, one test per file kind =================================================


def _fuzz(campaign: Campaign, make: Callable[[Draw], Example]) -> None:
    @_fuzz_settings()
    @given(st.data())
    def run(data: st.DataObject) -> None:
        t0 = time.perf_counter()
        ex = make(data.draw)
        campaign.make_s += time.perf_counter() - t0
        campaign.run(ex)

    run()
    campaign.finish()


def _sample(draw: Draw, weighted: dict[str, int]) -> str:
    return draw(st.sampled_from([k for k, w in weighted.items() for _ in range(w)]))


@pytest.mark.slow
def test_fuzz_scene_files(tmp_path, scene_files):
    """Scene JSON: `onboard plan --scenario FILE` and `sim-hw execute --scenario FILE`."""
    campaign = Campaign("scene", tmp_path)

    def make(draw: Draw | None, entry: str = "", base: str = "") -> Example:
        # Both read the scene alike; a valid mutant costs ~0.15 s to plan, ~0.05 s to
        # execute (a plan of no pushes).
        entry = entry or _sample(draw, {"plan": 1, "execute": 1})
        base = base or draw(st.sampled_from(_SCENES))
        root = campaign.new_root()
        scene = root / "scene.json"
        shutil.copyfile(scene_files[base], scene)
        plan0 = root / "plan0.json"
        shutil.copyfile(scene_files[f"{base}-plan0"], plan0)
        steps: list[str] = [f"base {base}"]
        if draw is not None:
            mutate_file(draw, scene, "json", steps)
            # The plan made for the mutant, when it reads: execute then runs it.
            plan = None
            if entry == "execute" and scene.is_file():
                plan = _empty_plan_for(scene, campaign.io_dir)
            if plan is not None:
                _write_fresh(plan0, plan)
        if entry == "plan":
            argv = ["onboard", "plan", "--scenario", str(scene), *_PLAN_ARGS]
            argv += ["--out", str(root / "plan-out.json")]
            return Example(entry, root, scene, argv, steps, [], ("plan-out.json",), check_plan)
        argv = ["sim-hw", "execute", "--scenario", str(scene), "--plan", str(plan0), "--json"]
        return Example(
            entry, root, scene, argv, steps, [plan0], (), check_execution, ok_codes=_RESULT_CODES
        )

    campaign.baseline(make(None, "plan", "one-box"))
    campaign.baseline(make(None, "execute", "one-box"))
    _fuzz(campaign, make)


@pytest.mark.slow
def test_fuzz_plan_files(tmp_path, plan_files):
    """Plan JSON (`onboard plan --out`): `sim-hw execute --scenario one-box --plan FILE`."""
    campaign = Campaign("plan", tmp_path)

    def make(draw: Draw | None, base: str | None = None) -> Example:
        base = base or draw(st.sampled_from(["plan1", "plan0"]))
        root = campaign.new_root()
        plan = root / "plan.json"
        shutil.copyfile(plan_files[base], plan)
        steps = [f"base {base}"]
        if draw is not None:
            mutate_file(draw, plan, "json", steps)
        argv = ["sim-hw", "execute", "--scenario", "one-box", "--plan", str(plan), "--json"]
        return Example(
            "execute", root, plan, argv, steps, [], (), check_execution, ok_codes=_RESULT_CODES
        )

    campaign.baseline(make(None, "plan1"))
    _fuzz(campaign, make)


@pytest.mark.slow
def test_fuzz_memory_files(tmp_path, scene_files, memory_files, model_dir):
    """Experience memory JSON: `onboard plan --algo ebtts --memory FILE` and
    `--remember FILE` (which adds to it)."""
    campaign = Campaign("memory", tmp_path)

    def make(draw: Draw | None, entry: str = "", base: str = "", scene: str = "") -> Example:
        entry = entry or draw(st.sampled_from(["recall", "remember"]))
        base = base or _sample(draw, {"seed": 1, "small": 2})
        # Probing an object costs ~0.6 s; the object-free scene reads the memory alike.
        scene = scene or _sample(draw, {"empty": 9, "one-box": 1})
        root = campaign.new_root()
        memory = root / "memory.json"
        shutil.copyfile(memory_files[base], memory)
        _link_tree(model_dir, root / "models")
        steps = [f"base {base}, scene {scene}"]
        if draw is not None:
            mutate_file(draw, memory, "json", steps)
        argv = ["onboard", "plan", "--scenario", str(scene_files[scene]), *_PLAN_ARGS]
        argv += ["--models", str(root / "models")]
        if entry == "recall":
            argv += ["--algo", "ebtts", "--memory", str(memory)]
            return Example(entry, root, memory, argv, steps, [], (), check_plan)
        argv += ["--algo", "tts", "--remember", str(memory)]
        ex = Example(entry, root, memory, argv, steps, [], ("memory.json",), check_remembering)
        ex.memory_bytes = memory.read_bytes() if memory.is_file() else None
        return ex

    campaign.baseline(make(None, "recall", "seed", "one-box"))
    campaign.baseline(make(None, "remember", "small", "empty"))
    _fuzz(campaign, make)


def _resign(models: Path, name: str) -> None:
    """Record the file's new checksum in the manifest, as a rebuilt-but-wrong model
    would have it (the reader's later checks, not the checksum, must catch it)."""
    manifest = json.loads((models / "manifest.json").read_text())
    p = models / name
    manifest["files"][name] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
    _write_fresh(models / "manifest.json", (json.dumps(manifest, indent=1) + "\n").encode())


@pytest.mark.slow
def test_fuzz_model_folders(tmp_path, scene_files, memory_files, model_dir):
    """Recall-model folder: `onboard plan --models DIR` with ebtts (--memory) and with
    --remember into a new memory."""
    campaign = Campaign("model", tmp_path)

    def make(draw: Draw | None, entry: str = "", scene: str = "") -> Example:
        entry = entry or draw(st.sampled_from(["recall", "remember"]))
        # The model is used (not only read) only where an object is probed (~0.6 s).
        scene = scene or _sample(draw, {"empty": 3, "one-box": 1})
        root = campaign.new_root()
        models = root / "models"
        _link_tree(model_dir, models)
        memory = root / "seed.json"
        os.link(memory_files["seed"], memory)
        steps = [f"scene {scene}"]
        if draw is not None:
            name = _sample(draw, {"manifest.json": 2, "pca_basis.npz": 2, "object_memory.npz": 2})
            mutate_file(draw, models / name, "json" if name.endswith(".json") else "npz", steps)
            if (
                name.endswith(".npz")
                and (models / "manifest.json").is_file()
                and draw(st.booleans())
            ):
                steps.append(f"{name}: checksum re-signed in manifest.json")
                _resign(models, name)
        argv = ["onboard", "plan", "--scenario", str(scene_files[scene]), *_PLAN_ARGS]
        argv += ["--models", str(models)]
        if entry == "recall":
            argv += ["--algo", "ebtts", "--memory", str(memory)]
            return Example(entry, root, models, argv, steps, [memory], (), check_plan)
        argv += ["--algo", "tts", "--remember", str(root / "new-memory.json")]
        return Example(entry, root, models, argv, steps, [], ("new-memory.json",),
                       check_remembering)  # fmt: skip

    campaign.baseline(make(None, "recall", "one-box"))
    campaign.baseline(make(None, "remember", "empty"))
    _fuzz(campaign, make)


def _dataset_files(ds: Path) -> list[str]:
    return sorted(
        str(p.relative_to(ds)) for p in ds.rglob("*") if p.is_file() and p.suffix != ".tmp"
    )


def _mutate_folder(draw: Draw, ds: Path, steps: list[str]) -> None:
    """A change to the dataset folder's layout rather than to one file."""
    ids = sorted(p.name for p in (ds / "objects").iterdir())
    how = draw(st.sampled_from(["drop-object", "stray-object", "objects-file", "copy-object"]))
    steps.append(f"folder: {how}")
    oid = draw(st.sampled_from(ids))
    if how == "drop-object":
        shutil.rmtree(ds / "objects" / oid)
    elif how == "stray-object":
        (ds / "objects" / "fuzz-stray").mkdir()
    elif how == "objects-file":
        shutil.rmtree(ds / "objects")
        (ds / "objects").write_bytes(b"x")
    elif len(ids) == 1:
        (ds / "objects" / "fuzz-stray").mkdir()
    else:
        # Another object's logs under this id: what a hand-made merge of folders gives.
        other = draw(st.sampled_from([i for i in ids if i != oid]))
        shutil.rmtree(ds / "objects" / oid)
        shutil.copytree(ds / "objects" / other, ds / "objects" / oid, copy_function=os.link)


@pytest.mark.slow
def test_fuzz_dataset_folders(tmp_path, fit_dataset, resume_dataset):
    """Dataset folder: `onboard recall fit --data DIR` and `sim-hw dataset --out DIR`
    resuming it."""
    campaign = Campaign("dataset", tmp_path)

    def make(draw: Draw | None, entry: str = "") -> Example:
        entry = entry or draw(st.sampled_from(["fit", "resume"]))
        root = campaign.new_root()
        ds = root / "ds"
        _link_tree(fit_dataset if entry == "fit" else resume_dataset, ds)
        steps = [f"dataset {entry}"]
        if draw is not None:
            if _sample(draw, {"file": 9, "folder": 1}) == "folder":
                _mutate_folder(draw, ds, steps)
            else:
                files = _dataset_files(ds)
                if entry == "resume":
                    # Resuming reads the manifest and sees whether object.json exists;
                    # it never opens samples.npz (8 MB to mutate for nothing).
                    files = ["manifest.json"] * 3 + [f for f in files if f.endswith("t.json")]
                rel = draw(st.sampled_from(files))
                fmt = "npz" if rel.endswith(".npz") else "json"
                mutate_file(draw, ds / rel, fmt, steps, label=rel)
        if entry == "fit":
            out = root / "model-out"
            argv = ["onboard", "recall", "fit", "--data", str(ds), "--out", str(out), "--json"]
            return Example(entry, root, ds, argv, steps, [], ("model-out",), check_fit)
        argv = ["sim-hw", "dataset", *_DATASET_ARGS, "--out", str(ds)]
        # Resuming rewrites the manifest, and redoes an object it finds unfinished.
        return Example(entry, root, ds, argv, steps, [], ("ds/manifest.json", "ds/objects"),
                       check_dataset, ok_codes=_RESULT_CODES)  # fmt: skip

    campaign.baseline(make(None, "fit"))
    campaign.baseline(make(None, "resume"))
    _fuzz(campaign, make)


@pytest.mark.slow
def test_fuzz_obj_meshes(tmp_path, obj_files, resume_dataset):
    """OBJ mesh: a scene object's `spec.mesh_path` (`onboard plan`) and
    `sim-hw dataset --obj FILE`."""
    campaign = Campaign("obj", tmp_path)

    def make(draw: Draw | None, entry: str = "", base: str = "") -> Example:
        # A valid mesh costs a whole protocol (~1.3 s) through `sim-hw dataset`, 0.05 s
        # through a scene: the dataset entry is drawn 1 in 100.
        entry = entry or _sample(draw, {"scene": 99, "dataset": 1})
        base = base or draw(st.sampled_from(["cube", "prism"]))
        root = campaign.new_root()
        # A fresh file name per example: the OBJ parser caches per path.
        mesh = root / f"{base}-{campaign.n}.obj"
        shutil.copyfile(obj_files[base], mesh)
        steps = [f"base {base}"]
        if draw is not None:
            mutate_file(draw, mesh, "obj", steps)
        if entry == "scene":
            doc = json.loads(obj_files[f"{base}-scene"])
            doc["objects"][0]["spec"]["mesh_path"] = str(mesh)
            scene = root / "scene.json"
            scene.write_text(json.dumps(doc))
            xy_m = obj_files[f"{base}-xy"]

            def main(argv: list[str]) -> Any:
                # The scene a user would make from the mutant with import_obj, made in
                # the run's child (no fork of its own); when the mutant does not import,
                # the unmutated file's spec stays, and the reader must refuse it.
                with contextlib.suppress(Exception), warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    scene.write_text(json.dumps(doc | {"objects": [_placed_mesh(mesh, xy_m)]}))
                import onboard.cli

                return onboard.cli.main(argv)

            argv = ["onboard", "plan", "--scenario", str(scene), *_PLAN_ARGS]
            argv += ["--out", str(root / "plan-out.json")]
            return Example(entry, root, mesh, argv, steps, [scene], ("plan-out.json",),
                           check_plan, main=main, scratch=("scene.json",))  # fmt: skip
        ds = root / "ds"
        _link_tree(resume_dataset, ds)
        argv = ["sim-hw", "dataset", *_DATASET_ARGS, "--out", str(ds), "--obj", str(mesh)]
        return Example(entry, root, mesh, argv, steps, [], ("ds/manifest.json", "ds/objects"),
                       check_dataset, ok_codes=_RESULT_CODES)  # fmt: skip

    campaign.baseline(make(None, "scene", "prism"))
    campaign.baseline(make(None, "dataset", "cube"))
    _fuzz(campaign, make)


# == the harness itself: what it must catch =============================================


def _raises(argv: list[str]) -> int:
    raise KeyError("fuzz")


def _sleeps(argv: list[str]) -> int:
    time.sleep(60)
    return 0


def _segfaults(argv: list[str]) -> int:
    os.kill(os.getpid(), signal.SIGSEGV)
    return 0


def _rewrites_and_says_two_lines(argv: list[str]) -> int:
    Path(argv[0]).write_text("{}")
    print("fuzz: error: " + argv[0] + ": bad", file=sys.stderr)
    print("and one more line", file=sys.stderr)
    return 2


def _refuses_well(argv: list[str]) -> int:
    print(f"fuzz: error: {argv[0]}: not a scene — fix it", file=sys.stderr)
    return 2


def test_the_harness_reports_an_escaping_exception_a_hang_and_a_crash(tmp_path):
    raised = run_isolated(_raises, [], tmp_path)
    assert raised.exception is not None and raised.exception["type"] == "KeyError"
    assert "Traceback" in raised.exception["traceback"]
    t0 = time.perf_counter()
    hung = run_isolated(_sleeps, [], tmp_path, timeout_s=0.5)
    assert hung.hang is not None and time.perf_counter() - t0 < 10
    crashed = run_isolated(_segfaults, [], tmp_path)
    assert crashed.crash is not None and "signal 11" in crashed.crash


def test_the_harness_counts_a_changed_input_and_a_second_stderr_line(tmp_path):
    campaign = Campaign("selftest", tmp_path, report_dir=None)
    root = campaign.new_root()
    target = root / "scene.json"
    target.write_text("[]")
    bad = Example("fake", root, target, ["fuzz", str(target)], main=_rewrites_and_says_two_lines)
    assert campaign.run(bad) == "bad-message"
    assert campaign.counts["changed-input"] == 1
    root = campaign.new_root()
    target = root / "scene.json"
    target.write_text("[]")
    good = Example("fake", root, target, ["fuzz", str(target)], main=_refuses_well)
    assert campaign.run(good) == "refused"
    assert campaign.counts == dict(campaign.counts, refused=1, accepted=0, traceback=0)


# == `make fuzz`: the summary of the reports =============================================


def summarise(report_dir: str | Path) -> str:
    """A table of every kind's counts and rates, then its findings."""
    docs = [json.loads(p.read_text()) for p in sorted(Path(report_dir).glob("*.json"))]
    head = (f"{'kind':8s} {'examples':>8s} {'accepted':>8s} {'refused':>8s} {'tracebacks':>10s}"
            f" {'changed':>8s} {'other':>6s} {'per s':>6s} {'minutes':>7s}")  # fmt: skip
    lines = [head]
    for d in docs:
        other = sum(d[c] for c in ("hang", "crash", "bad-message", "bad-result", "bad-exit"))
        lines.append(
            f"{d['kind']:8s} {d['examples']:8d} {d['accepted']:8d} {d['refused']:8d} "
            f"{d['traceback']:10d} {d['changed-input']:8d} {other:6d} "
            f"{d['rate_per_s'] or 0:6.1f} {d['elapsed_s'] / 60:7.1f}"
        )
        for entry, s in d["by_entry"].items():
            lines.append(
                f"  {entry:10s} {s['examples']:6d} examples, {s.get('accepted', 0)} accepted, "
                f"{s['rate_per_s']} per s"
            )
    for d in docs:
        for f in d["findings"]:
            lines.append(
                f"\n[{d['kind']}/{f['entry']}] {f['category']}: {f['key']} (x{f['count']})"
            )
            lines.append("  mutation: " + " ; ".join(f["steps"]))
            if f["input_file"]:
                lines.append(f"  input: {f['input_file']}")
            lines += ["  " + ln for ln in f["detail"].splitlines()[-6:]]
    return "\n".join(lines)


if __name__ == "__main__":
    print(summarise(sys.argv[1] if len(sys.argv) > 1 else "out/fuzz"))
