"""What every file schema shares: a strict, frozen base model, the constrained number types, and
the translation of a pydantic ValidationError into one ConfigError line.

The models of the robot, trajectory and scenario tables (``sim.config``), of design files
(``design.files``) and of campaign files (``optimize.spec``) are built from these types, and so
are the domain objects' own checks (``require``), so every constraint is declared once.
"""
from __future__ import annotations

from typing import Annotated, Any, Literal, TypeVar, Union, get_args, get_origin

from pydantic import AfterValidator, BaseModel, ConfigDict, Discriminator, Field, Tag, TypeAdapter, ValidationError
from pydantic.json_schema import GenerateJsonSchema

from .errors import ConfigError, shorten

KEY_SHOWN = 120  # characters of a key path quoted in a message

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
UnionType = type(int | str)  # what ``X | Y`` makes (types.UnionType)


class Strict(BaseModel):
    """Base of every file model: unknown keys are refused, nothing is coerced (a string or a
    boolean is not a number), floats are finite, and a validated model never changes."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


MAGNITUDE = 1e12
"""The largest magnitude of any number in a file (gains, times, masses, limits, ...). No quantity of
a robot arm comes near it, and products of a few such numbers stay far from overflowing a 64-bit
float, so no arithmetic on file values turns into inf or NaN unnoticed."""
INT_MAX = 2**63 - 1
"""The largest whole number a file may hold (an SQLite INTEGER, a numpy int64)."""
SEED_MAX = 2**32 - 1
"""Seeds are whole numbers in 0 .. 2**32 - 1 (what every random generator of the workbench takes)."""
COUNT_MAX = 10**9
"""The largest count (evaluations of a budget): a billion evaluations is years of computing."""

# Physical quantities. The bounds are floats on purpose: messages read "a number >= 0.0".
Finite = Annotated[float, Field(ge=-MAGNITUDE, le=MAGNITUDE, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, le=MAGNITUDE, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, le=MAGNITUDE, allow_inf_nan=False)]
Fraction = Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)]
Count = Annotated[int, Field(ge=1, le=COUNT_MAX)]
NonNegativeInt = Annotated[int, Field(ge=0, le=INT_MAX)]
Seed = Annotated[int, Field(ge=0, le=SEED_MAX, description="a seed, 0 .. 2**32 - 1")]
Pair = Annotated[list[Finite], Field(min_length=2, max_length=2)]


def _label(value: str) -> str:
    if not 1 <= len(value) <= 100 or not value.isprintable():
        raise ValueError("a label of 1 to 100 printable characters")
    return value


Label = Annotated[str, AfterValidator(_label)]
"""A name shown in tables and reports (a design's, a check's): 1 to 100 printable characters."""


def at_most(kind: Any, limit: float) -> Any:
    """A number type ``kind`` (Positive, NonNegative, ...) with the smaller upper limit ``limit``
    (a physical plausibility limit: the JSON Schema and the messages say it).

    Parameters
    ----------
    kind : type
        A number type of this module.
    limit : float
        The largest value allowed.

    Returns
    -------
    typing.Annotated
        The limited type.
    """
    return Annotated[kind, Field(le=limit)]


def _distinct(values: list) -> list:
    if len(set(values)) != len(values):
        raise ValueError("distinct values")  # its text is what was expected
    return values


def distinct(kind: Any) -> Any:
    """A list type ``kind`` whose entries must differ (``uniqueItems`` in the JSON Schema).

    Parameters
    ----------
    kind : type
        A list type.

    Returns
    -------
    typing.Annotated
        The list type that refuses repeated entries.
    """
    return Annotated[kind, Field(json_schema_extra={"uniqueItems": True}), AfterValidator(_distinct)]


def tagged(key: str, tags: tuple[str, ...], default: str | None = None) -> Discriminator:
    """A discriminator that reads ``key`` of a table (``default`` when the key is absent), for a
    union whose members are ``Annotated[Model, Tag(tag)]``; an unknown tag names ``key``.

    Parameters
    ----------
    key : str
        The key that names the member.
    tags : tuple of str
        The members' tags, the first taken for a value that is no table.
    default : str or None
        The tag when the key is absent.

    Returns
    -------
    pydantic.Discriminator
        The union's discriminator.
    """

    def tag(value: Any) -> str | None:
        if isinstance(value, BaseModel):  # a validated model written out (model_dump)
            return getattr(value, key, default)
        if not isinstance(value, dict):
            return default or tags[0]  # the member then says "expected a table"
        found = value.get(key, default)
        return found if isinstance(found, str) else None

    return Discriminator(tag, custom_error_type="unknown_tag", custom_error_message="one of {tags}",
                         custom_error_context={"key": key, "tags": str(list(tags))})


def removable(kind: Any) -> Any:
    """``kind`` or the string "none" (which removes the value: a [[check]] dropping a sub-table).

    Parameters
    ----------
    kind : type
        The type of the value.

    Returns
    -------
    typing.Annotated
        The union of ``kind`` and ``"none"``.
    """
    return Annotated[Union[Annotated[Literal["none"], Tag("none")], Annotated[kind, Tag("value")]],
                     Discriminator(lambda v: "none" if v == "none" else "value")]


M = TypeVar("M", bound=BaseModel)
_ADAPTERS: dict[Any, TypeAdapter] = {}


def _adapter(kind: Any) -> TypeAdapter:
    """A cached validator of ``kind`` (strict, like the models: no coercion)."""
    if kind not in _ADAPTERS:
        config = None if _is_model(kind) else ConfigDict(strict=True)
        _ADAPTERS[kind] = TypeAdapter(kind, config=config)
    return _ADAPTERS[kind]


def validate(kind: type[M] | Any, data: Any, prefix: str = "") -> M | Any:
    """``data`` read as ``kind`` (a model, or a union of them such as ``RobotTable``); the first
    problem is a ConfigError whose key path starts with ``prefix``.

    Parameters
    ----------
    kind : type
        A pydantic model, or a union of them.
    data : object
        The data read from a file (tables as dicts).
    prefix : str
        The key path of ``data`` in its file, for the messages.

    Returns
    -------
    object
        The validated model.
    """
    try:
        return _adapter(kind).validate_python(data)
    except ValidationError as exc:
        raise config_error(exc, kind, prefix) from None


def require(key: str, kind: Any, value: Any, expected: str | None = None) -> None:
    """Check a domain object's ``value`` against the type its file model declares, so a value
    built in Python is refused like one read from a file.

    The error names ``key`` (plus the 1-based entry of a list); with ``expected`` it reports the
    whole value at ``key`` in those words instead.

    Parameters
    ----------
    key : str
        The value's key path, for the message.
    kind : type
        The type the file model declares.
    value : object
        The value to check.
    expected : str or None
        Words for the message, replacing the type's own.
    """
    try:
        _adapter(kind).validate_python(value)
    except ValidationError as exc:
        error = config_error(exc, kind, key)
        raise (error if expected is None else ConfigError(key, expected, value)) from None


def check_length(key: str, values: Any, n: int, what: str = "numbers (one per joint)") -> None:
    """Refuse a per-joint vector whose length is not the number of joints ``n``.

    Parameters
    ----------
    key : str
        The vector's key path, for the message.
    values : sequence
        The vector.
    n : int
        The number of joints.
    what : str
        What the entries are, for the message.
    """
    if len(values) != n:
        raise ConfigError(key, f"a list of {n} {what}", list(values))


def unknown_key(key: str, known: list[str], name: str) -> ConfigError:
    """The error for a key nobody reads (typos must not pass silently); a pasted 10 000-character
    key is shortened like any value, so the message stays one readable line.

    Parameters
    ----------
    key : str
        The unknown key's path.
    known : list of str
        The keys read at that place.
    name : str
        The unknown key as written.

    Returns
    -------
    ConfigError
        The error, to raise.
    """
    return ConfigError(short_key(key), f"no such key here; known keys are {sorted(known)}", name)


def short_key(key: str) -> str:
    """A key path for a message: at most KEY_SHOWN characters (a key can be as long as a value).

    Parameters
    ----------
    key : str
        A key path.

    Returns
    -------
    str
        The path, shortened.
    """
    return shorten(key, KEY_SHOWN)


def join(prefix: str, path: str) -> str:
    """``prefix`` and a key path: ``a`` + ``b`` is ``a.b``, ``a`` + ``[2]`` is ``a[2]``.

    Parameters
    ----------
    prefix : str
        The outer key path (may be empty).
    path : str
        The inner key path (may be empty).

    Returns
    -------
    str
        The joined path.
    """
    if not prefix or not path:
        return prefix or path
    return prefix + path if path.startswith("[") else f"{prefix}.{path}"


def config_error(exc: ValidationError, root: Any, prefix: str = "") -> ConfigError:
    """The first error of ``exc`` (validating ``root``) as a ConfigError with a dotted key path.

    A missing key next to an unknown one is most likely its typo: the unknown key is reported.

    Parameters
    ----------
    exc : pydantic.ValidationError
        What validation found.
    root : type
        The model (or union) validated.
    prefix : str
        The key path of the validated data in its file.

    Returns
    -------
    ConfigError
        The error, to raise.
    """
    errors = exc.errors(include_url=False)
    error = errors[0]
    if error["type"] == "missing":
        typo = (e for e in errors if e["type"] == "extra_forbidden" and e["loc"][:-1] == error["loc"][:-1])
        error = next(typo, error)
    kind, ctx, loc, got = error["type"], error.get("ctx") or {}, list(error["loc"]), error.get("input")
    path, owner = _key_path(root, loc)
    if kind in ("union_tag_invalid", "union_tag_not_found"):  # the tag's key, not the table, is wrong
        path, got = join(path, str(ctx["discriminator"]).strip("'")), ctx.get("tag")
    elif kind == "unknown_tag":
        path, got = join(path, ctx["key"]), got.get(ctx["key"]) if isinstance(got, dict) else got
    key = short_key(join(prefix, path))
    if kind == "extra_forbidden":
        return unknown_key(key, _keys(owner), str(loc[-1]))
    if kind in ("missing", "union_tag_not_found"):
        return ConfigError(key, "a value (the key is missing)")
    return ConfigError(key, _unrepresentable(kind, got) or _expected(kind, ctx, error["msg"]), got)


_PHRASES = {
    "float_type": "a number", "int_type": "a whole number", "bool_type": "true or false", "string_type": "a string",
    "finite_number": "a finite number", "list_type": "a list", "dict_type": "a table", "model_type": "a table",
    "model_attributes_type": "a table", "int_from_float": "a whole number",
}


def _bound(op: str, value: Any) -> str:
    """The words for a bound: a number >= 0.0 (a float bound), a whole number >= 1 (an integer one);
    a large float bound reads 1e+12, not 1000000000000.0."""
    text = f"{value:g}" if isinstance(value, float) and abs(value) >= 1e6 else str(value)
    return f"a {'whole ' if isinstance(value, int) else ''}number {op} {text}"


def _unrepresentable(kind: str, got: Any) -> str | None:
    """The words for a whole number too large for its field: one that no 64-bit float holds (in a
    number field) or that does not fit a 64-bit integer (in a whole-number field)."""
    if isinstance(got, bool) or not isinstance(got, int):
        return None
    if kind == "float_type":
        return f"a number of magnitude at most {MAGNITUDE:g} (this one does not even fit a 64-bit float)"
    return None


def _expected(kind: str, ctx: dict, message: str) -> str:
    """What pydantic's error ``kind`` expected, in the words of the workbench's messages."""
    if kind in _PHRASES:
        return _PHRASES[kind]
    if kind == "greater_than":
        return "a positive number" if ctx["gt"] == 0 else _bound(">", ctx["gt"])
    ops = {"greater_than_equal": ("ge", ">="), "less_than": ("lt", "<"), "less_than_equal": ("le", "<=")}
    if kind in ops:
        name, op = ops[kind]
        return _bound(op, ctx[name])
    if kind in ("too_short", "too_long"):
        count = ctx["min_length"] if kind == "too_short" else ctx["max_length"]
        return f"a list of at {'least' if kind == 'too_short' else 'most'} {count} entr{'y' if count == 1 else 'ies'}"
    if kind == "literal_error":
        return f"one of [{ctx['expected'].replace(' or ', ', ')}]"
    if kind == "union_tag_invalid":
        return f"one of [{ctx['expected_tags']}]"
    if kind == "value_error":  # a validator of ours: its text says what was expected
        return str(ctx["error"])
    return message


def _peel(kind: Any) -> Any:
    """``kind`` without Annotated metadata and without an Optional's None."""
    while True:
        if get_origin(kind) is Annotated:
            kind = get_args(kind)[0]
        elif _is_union(kind) and type(None) in get_args(kind):
            rest = [a for a in get_args(kind) if a is not type(None)]
            kind = rest[0] if len(rest) == 1 else Union[tuple(rest)]
        else:
            return kind


def _is_union(kind: Any) -> bool:
    return get_origin(kind) in (Union, UnionType)


def _is_model(kind: Any) -> bool:
    return isinstance(kind, type) and issubclass(kind, BaseModel)


def _member(union: Any, tag: str) -> Any:
    """The member of a tagged union that ``tag`` selects (by its Tag or its Literal field)."""
    for member in get_args(union):
        if get_origin(member) is Annotated and any(getattr(m, "tag", None) == tag for m in get_args(member)[1:]):
            return member
        model = _peel(member)
        if _is_model(model) and any(get_origin(f.annotation) is Literal and tag in get_args(f.annotation)
                                    for f in model.model_fields.values()):
            return member
    return None


def _field(model: Any, name: str) -> Any:
    """The declared type of key ``name`` (a field name or its alias) of a model or table type."""
    if _is_model(model):
        for field_name, field in model.model_fields.items():
            if name in (field_name, field.alias):
                return Annotated[(field.annotation, *field.metadata)] if field.metadata else field.annotation
        return None
    if get_origin(model) is dict:
        return get_args(model)[1]
    return None


def _keys(model: Any) -> list[str]:
    return [f.alias or name for name, f in model.model_fields.items()] if _is_model(model) else []


def _key_path(root: Any, loc: list) -> tuple[str, Any]:
    """(dotted key path with 1-based list entries, the model whose key is last) of a pydantic
    ``loc``; the tags pydantic puts in ``loc`` for tagged unions are not keys and are dropped."""
    path, kind, owner = "", root, None
    for item in loc:
        kind = _peel(kind)
        if _is_union(kind) and isinstance(item, str):
            kind = _member(kind, item)
            continue
        if isinstance(item, int):
            path += f"[{item + 1}]"
            args = get_args(kind)
            kind = args[0] if get_origin(kind) in (list, tuple) and args else None
        else:
            path = join(path, item)
            owner = kind
            kind = _field(kind, item)
    return path, _peel(owner)


class TomlJsonSchema(GenerateJsonSchema):
    """JSON Schema for TOML files: TOML has no null, and an absent key or table takes its
    default, so neither nulls nor whole default tables are shown (each key states its own)."""

    def nullable_schema(self, schema):
        return self.generate_inner(schema["schema"])

    def default_schema(self, schema):
        out = super().default_schema(schema)
        if out.get("default") is None or isinstance(out.get("default"), dict):
            out.pop("default", None)
        return out


def json_schema(model: type[BaseModel]) -> dict[str, Any]:
    """The JSON Schema of a file model, for editors (taplo, Even Better TOML) and validators.

    Parameters
    ----------
    model : type of pydantic.BaseModel
        A file model.

    Returns
    -------
    dict
        The JSON Schema (draft 2020-12 dialect).
    """
    return {"$schema": JSON_SCHEMA_DIALECT, **model.model_json_schema(schema_generator=TomlJsonSchema)}

__all__ = ["Strict", "MAGNITUDE", "INT_MAX", "Finite", "Positive", "NonNegative", "Fraction", "Count",
           "NonNegativeInt", "Seed", "Pair", "Label", "at_most", "distinct", "tagged", "removable", "validate",
           "require", "check_length", "unknown_key", "short_key", "join", "config_error", "TomlJsonSchema",
           "json_schema"]
