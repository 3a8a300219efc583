"""Reading config files: YAML parsed safely, documents checked, pydantic errors as one line.

Split from :mod:`pendid.config` (which re-exports every name here): a YAML
file is read as UTF-8 (:func:`read_text`), parsed with a loader that refuses
a key given twice and hostile nesting (:func:`read_yaml`), checked for NaN,
inf and size (:func:`check_document`); a pydantic ``ValidationError`` becomes
one line naming the file and the key (:func:`format_validation_error`);
:class:`StrictModel` is the one base of every config section.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from pendid.errors import ConfigError, did_you_mean, known_keys, shown
from pendid.limits import MAX_CONFIG_DEPTH, MAX_CONFIG_NODES

__all__ = ["StrictModel", "format_validation_error", "read_text", "read_yaml", "check_document", "file_sha256"]



class StrictModel(BaseModel):
    """Base of every config section: unknown keys refused, frozen, defaults validated, numbers finite.

    ``allow_inf_nan=False``: a number in a config is finite (NaN or inf given
    as text is refused too).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


def _loc(loc: tuple) -> str:
    """A key path as text, ``runs[0].outputs.theta``; control characters in keys shown escaped."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(part))
    return out


def format_validation_error(
    path: Path | str,
    err: ValidationError,
    *,
    section: str | None = None,
    union_tags: tuple[str, ...] = (),
    union_name: str = "type",
) -> str:
    """One line for a pydantic error: ``file: section.key.path: what was expected (found ...)``.

    ``section`` prefixes the key path (a command's own config section);
    ``union_tags`` are the type names of a discriminated union, dropped from
    the path and listed when an unknown type is given.
    """
    errors = err.errors()
    # a misspelt key also makes the intended key "missing": name the misspelling
    first = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc_parts = first["loc"]
    # drop the tags pydantic puts in the path: validator wrappers and a discriminated union's type
    parts = [
        part
        for i, part in enumerate(loc_parts)
        if not (isinstance(part, str) and part in ("function-after", "str"))
        and not (part in union_tags and i > 0 and isinstance(loc_parts[i - 1], int))
    ]
    loc = _loc(tuple(parts))
    if section:
        loc = section + ("." + loc if loc else "")
    kind = first["type"]
    found = first.get("input")
    if kind == "extra_forbidden":
        root = _model_class(err.title)
        hint = did_you_mean(loc_parts[-1], known_keys(root, loc_parts)) if root is not None and loc_parts else ""
        msg = "unknown key" + (f" ({hint})" if hint else "")
    elif kind == "missing":
        msg = "required key missing"
    elif kind == "finite_number":
        msg = f"expected a finite number, found {shown(found)}"
    elif kind == "union_tag_invalid" and union_tags:
        msg = f"unknown {union_name} {found.get('type')!r}" if isinstance(found, dict) else first["msg"]
        msg += " (have: " + ", ".join(union_tags) + ")"
    else:
        msg = first["msg"].removeprefix("Value error, ")
        if found is not None and not isinstance(found, (dict, list)):
            msg += f" (found {shown(found)})"
    more = f" (and {err.error_count() - 1} more problems)" if err.error_count() > 1 else ""
    return f"{path}: {loc or '<top>'}: {msg}{more}"


def _model_class(title: str) -> type[BaseModel] | None:
    """The config model class a ValidationError's ``title`` names, when exactly one has that name."""
    found, todo = [], [BaseModel]
    while todo:
        for sub in todo.pop().__subclasses__():
            todo.append(sub)
            if sub.__name__ == title and sub not in found:
                found.append(sub)
    return found[0] if len(found) == 1 else None


_BREAKS = "\0 \t\r\n\x85\u2028\u2029"


def _bracket_group(scanner, at: int) -> int:
    """Length of a ``[...]`` starting ``at`` characters ahead and closed on the same line with none of
    ``, [ { }`` inside; 0 if there is none."""
    k = at + 1
    while True:
        ch = scanner.peek(k)
        if ch == "]":
            return k + 1 - at
        if ch in ",[{}" or ch in "\0\r\n\x85\u2028\u2029":
            return 0
        k += 1


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe YAML loader that refuses a key given twice in one mapping, and reads a bracketed unit inside
    a flow mapping as part of the name: ``{tau: torque [N m]}`` is ``{"tau": "torque [N m]"}``.

    Plain YAML ends a name inside ``{...}`` at the ``[`` (an error there: a
    sequence cannot follow a scalar without a comma), so the extension gives
    a meaning only to text plain YAML refuses.  A name that starts with
    ``[`` stays a sequence; commas still end a name.
    """

    def scan_plain(self):  # noqa: C901 - PyYAML's Scanner.scan_plain (MIT), with the bracket group added
        chunks = []
        start_mark = self.get_mark()
        end_mark = start_mark
        indent = self.indent + 1
        spaces = []
        while True:
            length = 0
            if self.peek() == "#":
                break
            while True:
                ch = self.peek(length)
                if self.flow_level and ch == "[" and (chunks or length):
                    group = _bracket_group(self, length)
                    if group:
                        length += group
                        continue
                ends_key = ch == ":" and self.peek(length + 1) in _BREAKS + (",[]{}" if self.flow_level else "")
                if ch in _BREAKS or ends_key or (self.flow_level and ch in ",?[]{}"):
                    break
                length += 1
            if length == 0:
                break
            self.allow_simple_key = False
            chunks.extend(spaces)
            chunks.append(self.prefix(length))
            self.forward(length)
            end_mark = self.get_mark()
            spaces = self.scan_plain_spaces(indent, start_mark)
            if not spaces or self.peek() == "#" or (not self.flow_level and self.column < indent):
                break
        return yaml.tokens.ScalarToken("".join(chunks), True, start_mark, end_mark)


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"key {key!r} given twice (first at line {seen[key] + 1})", key_node.start_mark
            )
        seen[key] = key_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_text(path: Path, what: str = "file") -> str:
    """A file's text, decoded as UTF-8; anything else is one ConfigError line naming the first bad byte."""
    raw = path.read_bytes()
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"{path}: expected a UTF-8 text {what}, found byte 0x{raw[exc.start]:02x} at line {line} "
            f"(offset {exc.start})"
        ) from None


def check_document(doc: object, where: str) -> None:
    """Refuse a parsed YAML/JSON document that is too deep, too large, or holds a NaN or inf number.

    The walk is iterative (no recursion on hostile nesting); the caps are
    :data:`pendid.limits.MAX_CONFIG_DEPTH` and :data:`pendid.limits.MAX_CONFIG_NODES`.

    Raises
    ------
    ConfigError
        ``where: key.path: expected a finite number, found nan`` and the like.
    """
    stack: list[tuple[object, tuple, int]] = [(doc, (), 0)]
    seen = 0
    while stack:
        node, loc, depth = stack.pop()
        seen += 1
        if seen > MAX_CONFIG_NODES:
            raise ConfigError(f"{where}: more than {MAX_CONFIG_NODES:,} values (pendid's fixed cap for one document)")
        if depth > MAX_CONFIG_DEPTH:
            raise ConfigError(
                f"{where}: {_loc(loc[:3])}...: nested deeper than {MAX_CONFIG_DEPTH} levels "
                "(pendid's fixed cap for one document)"
            )
        if isinstance(node, float) and not math.isfinite(node):
            raise ConfigError(f"{where}: {_loc(loc) or '<top>'}: expected a finite number, found {node}")
        if isinstance(node, dict):
            stack.extend((v, loc + (str(k),), depth + 1) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, loc + (i,), depth + 1) for i, v in enumerate(node))


def _check_yaml_depth(text: str, path: Path) -> None:
    """Refuse nesting deeper than MAX_CONFIG_DEPTH from the event stream, before any recursive construction."""
    depth = 0
    for event in yaml.parse(text, Loader=_UniqueKeyLoader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_CONFIG_DEPTH:
                raise ConfigError(
                    f"{path}: line {event.start_mark.line + 1}: nested deeper than {MAX_CONFIG_DEPTH} levels "
                    "(pendid's fixed cap for one document)"
                )
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1


def read_yaml(path: Path) -> object:
    """Parse a UTF-8 YAML file, refusing duplicate keys, NaN/inf numbers and hostile nesting (one ConfigError line)."""
    text = read_text(path, "YAML file")
    try:
        _check_yaml_depth(text, path)
        doc = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        # inside {...} or [...] a comma or a brace ends a name and a leading [ starts a list (a unit [..]
        # after a word is part of the name: _UniqueKeyLoader); on its own line only the leading [ does
        hint = ("; inside {...} a column name that starts with [ or holds a comma or braces needs quotes "
                "({q: \"[rad] angle\"})") if "flow" in str(getattr(exc, "context", "")) else ""
        raise ConfigError(f"{path}: not valid YAML{where}: {getattr(exc, 'problem', exc)}{hint}") from None
    except RecursionError:
        raise ConfigError(
            f"{path}: not valid YAML: nested deeper than {MAX_CONFIG_DEPTH} levels (pendid's fixed cap)"
        ) from None
    check_document(doc, str(path))
    return doc


def file_sha256(path: Path | str) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
