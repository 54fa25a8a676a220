"""Field specifications: the one definition of a message's shape.

Every message type (:mod:`onboard.messages.types`) is a frozen dataclass whose fields
each carry a :class:`FieldSpec` (``Float``, ``Int``, ``Str``, ``Choice``, ``Bool``,
``Array`` or ``Struct``). From that single definition this module derives

* the JSON Schema of the type (:func:`json_schema`) — what MCAP channels register;
* the validator of untrusted payloads (:func:`from_payload`): exact types (a ``bool`` is
  not an ``int``), closed ranges (every number has finite bounds, so NaN and ±inf never
  pass), string lengths and patterns, array lengths, no missing and no unknown fields;
* the msgpack-ready form (:func:`to_payload`): plain dicts, lists, ints, floats and
  strings in field order, accepting numpy scalars and arrays on the way in.

The validator accepts exactly what the JSON Schema accepts (a test checks this on
random and mutated payloads), reading msgpack's types as JSON Schema's: ``integer`` is
a msgpack integer (a float without fraction is not one), ``number`` an integer or a
float (a float field returns either as a float), ``string`` a str, ``boolean`` a bool,
``array`` a list, ``object`` a map with str keys.
"""

from __future__ import annotations

import dataclasses
import enum
import numbers
import re
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, TypeVar

from onboard.messages.errors import ValidationError

__all__ = [
    "JSON_SCHEMA_DIALECT",
    "Array",
    "Bool",
    "Choice",
    "FieldSpec",
    "Float",
    "Int",
    "MessageInfo",
    "Str",
    "Struct",
    "from_payload",
    "json_schema",
    "lookup",
    "message_info",
    "message_type",
    "message_types",
    "spec",
    "struct_type",
    "to_payload",
    "validate",
]

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

_SPEC = "onboard.messages.spec"
_INFO = "_onboard_message_info"

T = TypeVar("T")


class FieldSpec(ABC):
    """What one field (or array item) may hold."""

    @abstractmethod
    def json_schema(self) -> dict[str, Any]:
        """The JSON Schema of the values this spec accepts."""

    @abstractmethod
    def check(self, value: Any) -> Any:
        """``value`` as decoded from msgpack, validated and converted to its Python form
        (tuples for arrays, dataclasses for structs, enum members for choices).
        Raises :class:`ValidationError` with a field path relative to this value."""

    @abstractmethod
    def dump(self, value: Any) -> Any:
        """The msgpack-ready form of a Python value: type conversions only (numpy scalars
        and arrays are accepted); ranges are :meth:`check`'s job."""


def _number_text(x: float) -> str:
    return repr(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


@dataclasses.dataclass(frozen=True)
class Float(FieldSpec):
    """A finite float in ``[minimum, maximum]``."""

    minimum: float
    maximum: float

    def __post_init__(self) -> None:
        if not -float("inf") < self.minimum <= self.maximum < float("inf"):
            raise ValueError(f"Float bounds must be finite and ordered: {self}")

    @property
    def rule(self) -> str:
        lo, hi = _number_text(self.minimum), _number_text(self.maximum)
        return f"is not a finite number in [{lo}, {hi}]"

    def json_schema(self) -> dict[str, Any]:
        return {"type": "number", "minimum": self.minimum, "maximum": self.maximum}

    def check(self, value: Any) -> float:
        t = type(value)
        if (t is float or t is int) and self.minimum <= value <= self.maximum:
            return float(value)
        raise ValidationError("", value, self.rule)

    def dump(self, value: Any) -> float:
        if type(value) is float:
            return value
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValidationError("", value, "is not a number")
        return float(value)


@dataclasses.dataclass(frozen=True)
class Int(FieldSpec):
    """An integer in ``[minimum, maximum]`` (never a bool)."""

    minimum: int
    maximum: int

    @property
    def rule(self) -> str:
        return f"is not an integer in [{self.minimum}, {self.maximum}]"

    def json_schema(self) -> dict[str, Any]:
        return {"type": "integer", "minimum": self.minimum, "maximum": self.maximum}

    def check(self, value: Any) -> int:
        if type(value) is int and self.minimum <= value <= self.maximum:
            return value
        raise ValidationError("", value, self.rule)

    def dump(self, value: Any) -> int:
        if type(value) is int:
            return value
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValidationError("", value, "is not an integer")
        return int(value)


@dataclasses.dataclass(frozen=True)
class Str(FieldSpec):
    """A string of ``min_length``..``max_length`` characters, all matching
    ``pattern`` (a regular expression the whole string must match; keep it to the
    syntax Python and ECMA-262 share: character classes and quantifiers)."""

    max_length: int
    min_length: int = 0
    pattern: str = r"[^\x00-\x1f\x7f]*"  # no control characters
    _regex: re.Pattern[str] = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_regex", re.compile(self.pattern))

    @property
    def rule(self) -> str:
        return (
            f"is not a string of {self.min_length}..{self.max_length} characters "
            f"matching {self.pattern}"
        )

    def json_schema(self) -> dict[str, Any]:
        return {
            "type": "string",
            "minLength": self.min_length,
            "maxLength": self.max_length,
            "pattern": f"^(?:{self.pattern})$",
        }

    def check(self, value: Any) -> str:
        if (
            type(value) is str
            and self.min_length <= len(value) <= self.max_length
            and self._regex.fullmatch(value) is not None
        ):
            return value
        raise ValidationError("", value, self.rule)

    def dump(self, value: Any) -> str:
        if isinstance(value, enum.Enum) or not isinstance(value, str):
            raise ValidationError("", value, "is not a string")
        if not value.isascii():
            try:
                value.encode("utf-8")
            except UnicodeEncodeError:
                raise ValidationError("", value, "is not text (a lone surrogate)") from None
        return str(value)


@dataclasses.dataclass(frozen=True)
class Choice(FieldSpec):
    """One of the string values of an :class:`enum.Enum` (Python side: the member)."""

    enum_type: type[enum.Enum]

    @property
    def values(self) -> tuple[str, ...]:
        return tuple(m.value for m in self.enum_type)

    @property
    def rule(self) -> str:
        return f"is not one of {', '.join(self.values)}"

    def json_schema(self) -> dict[str, Any]:
        return {"type": "string", "enum": list(self.values)}

    def check(self, value: Any) -> enum.Enum:
        if type(value) is str:
            try:
                return self.enum_type(value)
            except ValueError:
                pass
        raise ValidationError("", value, self.rule)

    def dump(self, value: Any) -> str:
        if isinstance(value, self.enum_type):
            return value.value
        if type(value) is str and value in self.values:
            return value
        raise ValidationError("", value, self.rule)


@dataclasses.dataclass(frozen=True)
class Bool(FieldSpec):
    """``true`` or ``false``."""

    def json_schema(self) -> dict[str, Any]:
        return {"type": "boolean"}

    def check(self, value: Any) -> bool:
        if type(value) is bool:
            return value
        raise ValidationError("", value, "is not a boolean")

    def dump(self, value: Any) -> bool:
        if isinstance(value, bool):
            return value
        if type(value).__name__ == "bool_":  # numpy.bool_
            return bool(value)
        raise ValidationError("", value, "is not a boolean")


@dataclasses.dataclass(frozen=True)
class Array(FieldSpec):
    """``min_length``..``max_length`` items of one spec (Python side: a tuple)."""

    items: FieldSpec
    min_length: int
    max_length: int

    @classmethod
    def fixed(cls, items: FieldSpec, length: int) -> Array:
        return cls(items, length, length)

    @property
    def rule(self) -> str:
        if self.min_length == self.max_length:
            return f"is not an array of {self.min_length} items"
        return f"is not an array of {self.min_length}..{self.max_length} items"

    def json_schema(self) -> dict[str, Any]:
        return {
            "type": "array",
            "items": self.items.json_schema(),
            "minItems": self.min_length,
            "maxItems": self.max_length,
        }

    def check(self, value: Any) -> tuple[Any, ...]:
        if type(value) is not list or not self.min_length <= len(value) <= self.max_length:
            raise ValidationError("", value, self.rule)
        item = self.items.check
        out = []
        for i, v in enumerate(value):
            try:
                out.append(item(v))
            except ValidationError as exc:
                raise exc.within(f"[{i}]") from None
        return tuple(out)

    def dump(self, value: Any) -> list[Any]:
        if isinstance(value, (list, tuple)):
            seq = value
        elif hasattr(value, "tolist") and hasattr(value, "ndim") and value.ndim == 1:
            seq = value.tolist()  # a 1-D numpy array
        else:
            raise ValidationError("", value, "is not a sequence")
        item = self.items.dump
        out = []
        for i, v in enumerate(seq):
            try:
                out.append(item(v))
            except ValidationError as exc:
                raise exc.within(f"[{i}]") from None
        return out


@dataclasses.dataclass(frozen=True)
class Struct(FieldSpec):
    """A nested dataclass declared with :func:`struct_type` or :func:`message_type`."""

    cls: type

    def json_schema(self) -> dict[str, Any]:
        return _info(self.cls).object_schema(described=False)

    def check(self, value: Any) -> Any:
        return _info(self.cls).check(value)

    def dump(self, value: Any) -> dict[str, Any]:
        return _info(self.cls).dump(value)


def spec(field_spec: FieldSpec, description: str) -> dict[str, Any]:
    """Field metadata for a message dataclass: ``x_m: float =
    dataclasses.field(metadata=spec(Float(-1e3, 1e3), "x position, m"))``."""
    return {_SPEC: (field_spec, description)}


@dataclasses.dataclass(frozen=True)
class MessageInfo:
    """What the registry knows about one message (or nested struct) type."""

    name: str
    cls: type
    description: str
    wire: bool
    fields: tuple[tuple[str, FieldSpec, str], ...]

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f[0] for f in self.fields)

    def object_schema(self, *, described: bool = True) -> dict[str, Any]:
        """The JSON Schema object of this type; ``described`` adds its description (a
        nested struct takes its field's description instead)."""
        props = {name: {"description": doc, **fs.json_schema()} for name, fs, doc in self.fields}
        head = {"type": "object", "description": self.description} if described else {}
        return {
            **(head or {"type": "object"}),
            "properties": props,
            "required": list(self.field_names),
            "additionalProperties": False,
        }

    def check(self, value: Any) -> Any:
        if type(value) is not dict:
            raise ValidationError("", value, f"is not a map ({self.name})")
        kwargs = {}
        for name, fs, _ in self.fields:
            try:
                raw = value[name]
            except KeyError:
                raise ValidationError(name, None, "is missing") from None
            try:
                kwargs[name] = fs.check(raw)
            except ValidationError as exc:
                raise exc.within(name) from None
        if len(value) != len(self.fields):
            for k in value:
                if k not in kwargs:
                    raise ValidationError(
                        str(k)[:40] if isinstance(k, str) else repr(k)[:40],
                        k,
                        f"is not a field of {self.name}",
                    )
        return self.cls(**kwargs)

    def dump(self, value: Any) -> dict[str, Any]:
        if not isinstance(value, self.cls):
            raise ValidationError("", value, f"is not a {self.cls.__name__}")
        out = {}
        for name, fs, _ in self.fields:
            try:
                out[name] = fs.dump(getattr(value, name))
            except ValidationError as exc:
                raise exc.within(name) from None
        return out


_REGISTRY: dict[str, MessageInfo] = {}


def _declare(cls: type, name: str, description: str, wire: bool, register: bool) -> None:
    if not dataclasses.is_dataclass(cls) or not cls.__dataclass_params__.frozen:  # type: ignore[attr-defined]
        raise TypeError(f"{cls.__name__} must be a frozen dataclass")
    fields = []
    for f in dataclasses.fields(cls):
        if _SPEC not in f.metadata:
            raise TypeError(f"{cls.__name__}.{f.name} has no field spec")
        fs, doc = f.metadata[_SPEC]
        fields.append((f.name, fs, doc))
    info = MessageInfo(name, cls, description, wire, tuple(fields))
    if register:
        if name in _REGISTRY:
            raise TypeError(f"message type {name} is defined twice")
        _REGISTRY[name] = info
    setattr(cls, _INFO, info)


def message_type(name: str, *, wire: bool) -> Callable[[type[T]], type[T]]:
    """Class decorator registering a frozen dataclass as message type ``name``.

    ``wire=True``: it travels in envelopes between nodes (:mod:`~onboard.messages.
    envelope` decodes only wire types); ``wire=False``: it is only ever written to
    recordings (e.g. the dataset's body states). The class docstring becomes the
    schema's description.
    """

    def decorate(cls: type[T]) -> type[T]:
        _declare(cls, name, _doc(cls), wire, register=True)
        return cls

    return decorate


def struct_type(cls: type[T]) -> type[T]:
    """Class decorator for a frozen dataclass used inside messages (:class:`Struct`)."""
    _declare(cls, cls.__name__, _doc(cls), False, register=False)
    return cls


def _doc(cls: type) -> str:
    return " ".join((cls.__doc__ or "").split())


def _info(cls: type) -> MessageInfo:
    try:
        return cls.__dict__[_INFO]
    except (KeyError, AttributeError):
        raise TypeError(f"{cls!r} is not a message type") from None


def message_info(message_or_type: Any) -> MessageInfo:
    """The registry entry of a message type or of an instance of one."""
    cls = message_or_type if isinstance(message_or_type, type) else type(message_or_type)
    return _info(cls)


def lookup(name: str) -> MessageInfo | None:
    """The registered message type called ``name``, or None."""
    return _REGISTRY.get(name)


def message_types(*, wire: bool | None = None) -> tuple[type, ...]:
    """Every registered message type (only wire or only recording types if asked)."""
    return tuple(i.cls for i in _REGISTRY.values() if wire is None or i.wire == wire)


def json_schema(cls: type) -> dict[str, Any]:
    """The JSON Schema of a message type's payload (not enveloped)."""
    info = _info(cls)
    return {"$schema": JSON_SCHEMA_DIALECT, "title": info.name, **info.object_schema()}


def to_payload(message: Any) -> dict[str, Any]:
    """The msgpack-ready dict of a message, fields in declaration order. Converts types
    (numpy → Python, tuples → lists, enums → strings) but checks no ranges."""
    return message_info(message).dump(message)


def from_payload(cls: type[T], payload: Any) -> T:
    """Validate an untrusted payload (as msgpack decoded it) into a ``cls`` instance."""
    return _info(cls).check(payload)


def validate(message: Any) -> None:
    """Raise :class:`ValidationError` unless ``message`` satisfies its type's schema."""
    info = message_info(message)
    info.check(info.dump(message))
