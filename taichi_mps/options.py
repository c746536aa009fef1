"""Settings declared once: type, default, range, choices and documentation per field.

A settings section is a dataclass whose fields are made with :func:`spec`; the metadata
drives everything that used to be written by hand in several places:

* :func:`load_section` checks a raw (TOML) table against the section, naming the dotted key
  path of every error and suggesting the nearest key for a misspelt one;
* :func:`check_fields` checks an already-built object the same way (the solver's
  parameters are checked with it, so Python users get the scene's messages);
* :func:`markdown_table` writes the documentation table of a section (``scenes/README.md``
  is generated from it).

Cross-field rules (``preconditioner = "ssor"`` needs ``pair_weights``) are plain functions
next to the section they constrain; they raise :class:`~taichi_mps.errors.SettingError`
with the key path too.  Modelled on Genesis' typed options with validators.
"""
from __future__ import annotations

import dataclasses
import difflib
import json
import math
from dataclasses import field

from .errors import SettingError


def spec(default=dataclasses.MISSING, *, kind=None, lo=None, hi=None, lo_open=False, hi_open=False,
         choices=None, optional=False, doc="", param=None, units="", group=""):
    """A dataclass field with its validation rule and documentation attached as metadata.

    ``kind``: ``bool``, ``int``, ``float``, ``str``, ``"vector"`` (numbers, one per axis),
    ``"vector3"``, ``list`` (numbers), ``"points"`` (an array of arrays of numbers, all of
    one length: a polygon's vertices), a section dataclass, or ``(list, Section)`` for an
    array of tables.  ``param``: the name of the solver parameter the field becomes, when
    it differs from the key.  ``group``: the component the setting belongs to (the reference
    tables are split by it)."""
    meta = dict(kind=kind, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices,
                optional=optional, doc=doc, param=param, units=units, group=group)
    if isinstance(default, list):
        return field(default_factory=lambda d=default: list(d), metadata=meta)
    return field(default=default, metadata=meta)


def declared(cls):
    """The declared (non-internal) fields of a section, by name."""
    return {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}


def default_at(cls, path):
    """The declared default of the field at a flat key path of section ``cls`` ("particles.jitter",
    "wall[0].wall_layers"), or ``dataclasses.MISSING`` where the path names no field or the
    field has no default."""
    parts = path.split(".")
    for depth, part in enumerate(parts):
        f = declared(cls).get(part.split("[")[0]) if dataclasses.is_dataclass(cls) else None
        if f is None:
            return dataclasses.MISSING
        if depth < len(parts) - 1:
            kind = f.metadata.get("kind")
            cls = kind[1] if isinstance(kind, tuple) else kind
            continue
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
        return f.default
    return dataclasses.MISSING


def _fmt(v):
    # a string as TOML writes it: quotes and control characters escaped, so a message stays one line
    if isinstance(v, bool):
        return "true" if v else "false"
    return json.dumps(v, ensure_ascii=False) if isinstance(v, str) else repr(v)


def allowed_text(m, what):
    """'a number > 0 and <= 1', 'one of pnd, divergence, mixed', ..."""
    if m["choices"]:
        return "one of " + ", ".join(map(str, m["choices"]))
    parts = []
    if m["lo"] is not None:
        parts.append(f"{'>' if m['lo_open'] else '>='} {m['lo']}")
    if m["hi"] is not None:
        parts.append(f"{'<' if m.get('hi_open') else '<='} {m['hi']}")
    return what + (" " + " and ".join(parts) if parts else "")


def bad(key, value, expected):
    raise SettingError(key, f"{key} = {_fmt(value)}: expected {expected}")


def _check_range(m, v, key, what):
    if m["choices"] and v not in m["choices"]:
        bad(key, v, allowed_text(m, what))
    lo, hi = m["lo"], m["hi"]
    if lo is not None and (v < lo or (m["lo_open"] and v == lo)):
        bad(key, v, allowed_text(m, what))
    if hi is not None and (v > hi or (m.get("hi_open") and v == hi)):
        bad(key, v, allowed_text(m, what))


def check_value(m, v, key):
    """``v`` checked (and ints widened to float where a float is declared) against ``m``."""
    kind = m["kind"]
    if v is None and m["optional"]:
        return None
    if isinstance(kind, tuple):  # array of tables
        if not isinstance(v, list):
            bad(key, v, "an array of tables ([[...]])")
        return [load_section(kind[1], item, f"{key}[{i}]") for i, item in enumerate(v)]
    if dataclasses.is_dataclass(kind):
        return load_section(kind, v, key)
    if kind is bool:
        if not isinstance(v, bool):
            bad(key, v, "true or false")
        return v
    if kind is int:
        if isinstance(v, bool) or not isinstance(v, int):
            bad(key, v, allowed_text(m, "an integer"))
        _check_range(m, v, key, "an integer")
        return v
    if kind is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            bad(key, v, allowed_text(m, "a number"))
        v = float(v)
        if not math.isfinite(v):
            bad(key, v, allowed_text(m, "a finite number"))
        _check_range(m, v, key, "a number")
        return v
    if kind is str:
        if not isinstance(v, str):
            bad(key, v, "a string" if not m["choices"] else "one of " + ", ".join(m["choices"]))
        if m["choices"] and v not in m["choices"]:
            bad(key, v, "one of " + ", ".join(m["choices"]))
        return v
    if kind == "points":
        if not isinstance(v, list) or not v:
            bad(key, v, "an array of points ([[x, y], ...])")
        pts = [check_value(dict(m, kind=list), p, f"{key}[{i}]") for i, p in enumerate(v)]
        if len({len(p) for p in pts}) != 1:
            bad(key, v, "points of one length each")
        return pts
    if kind in ("vector", "vector3", list):
        if isinstance(v, tuple):
            v = list(v)
        if not isinstance(v, list) or not v or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool) for c in v):
            bad(key, v, "an array of numbers")
        if not all(math.isfinite(c) for c in v):
            bad(key, v, "an array of finite numbers")
        if kind == "vector3" and len(v) != 3:
            bad(key, v, "an array of 3 numbers")
        return [float(c) for c in v]
    raise AssertionError(kind)


def load_section(cls, raw, key):
    """An instance of section ``cls`` from the raw table ``raw`` found at ``key``."""
    if not isinstance(raw, dict):
        bad(key or "(top level)", raw, "a table")
    fields = declared(cls)
    for k in raw:
        if k not in fields:
            near = difflib.get_close_matches(k, list(fields), n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            where = f"{key}.{k}" if key else k
            raise SettingError(where, f"unknown key '{where}'{hint} (allowed: {', '.join(sorted(fields))})")
    out = {}
    for name, f in fields.items():
        sub = f"{key}.{name}" if key else name
        if name in raw:
            out[name] = check_value(f.metadata, raw[name], sub)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise SettingError(sub, f"{sub}: missing (required)")
    return cls(**out)


def check_fields(obj, sections, prefix_of):
    """Check the attributes of ``obj`` declared in ``sections`` (scalar fields only).

    ``prefix_of(section)`` gives the key path prefix (``numerics``) used in messages; the
    attribute read is the field's ``param`` name where it has one."""
    for sec in sections:
        for name, f in declared(sec).items():
            m = f.metadata
            if dataclasses.is_dataclass(m["kind"]) or isinstance(m["kind"], tuple):
                continue
            attr = m.get("param") or name
            check_value(m, getattr(obj, attr), f"{prefix_of(sec)}.{name}")


def _default_text(f):
    if f.default_factory is not dataclasses.MISSING:
        return repr(f.default_factory())
    if f.default is dataclasses.MISSING:
        return "required"
    d = f.default
    if d is None:
        return "—"
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, str):
        return f'"{d}"'
    return repr(d)


def _type_text(m):
    kind = m["kind"]
    if isinstance(kind, tuple):
        return f"array of [{kind[1].__name__.lower()}] tables"
    if dataclasses.is_dataclass(kind):
        return f"[{kind.__name__.lower()}] table"
    names = {bool: "bool", int: "int", float: "float", str: "string", "vector": "array (one per axis)",
             "vector3": "array of 3", list: "array", "points": "array of points"}
    return names[kind]


def _allowed(m):
    if m["choices"]:
        return ", ".join(f"`{c}`" if isinstance(c, str) else str(c) for c in m["choices"])
    text = allowed_text(m, "")
    return text.strip() or "—"


def _row(prefix, name, f):
    m = f.metadata
    doc = m["doc"] + (f" [{m['units']}]" if m.get("units") else "")
    return (f"| `{prefix}{name}` | {_type_text(m)} | {_default_text(f)} | {_allowed(m)} | "
            f"{doc.replace('|', '/')} |")


def markdown_table(cls, prefix):
    """The documentation table of section ``cls`` (key, type, default, allowed, meaning); a
    section whose fields declare groups gets one table per group, in declaration order."""
    head = ["| key | type | default | allowed | meaning |", "|---|---|---|---|---|"]
    groups = {}
    for name, f in declared(cls).items():
        groups.setdefault(f.metadata.get("group") or "", []).append(_row(prefix, name, f))
    if list(groups) == [""]:
        return "\n".join(head + groups[""])
    return "\n\n".join(f"*{g}*\n\n" + "\n".join(head + rows) for g, rows in groups.items())
