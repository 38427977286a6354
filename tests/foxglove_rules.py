"""Foxglove's JSON-Schema rules, re-implemented in Python to check bsrtrack's logs.

Foxglove opens a JSON channel by passing its JSON Schema to ``parseJsonSchema``
(package ``@foxglove/mcap-support``, file ``parseJsonSchema.ts``, called by
``parseChannel``); if that throws, the channel is dropped.  `parse_json_schema`
applies the same checks, in the same order, and raises where it throws:

- the (sub)schema must have ``"type": "object"``;
- it must have ``properties`` (``Object.entries(undefined)`` throws "Cannot
  convert undefined or null to object");
- a field with ``oneOf``: every alternative must have a numeric ``const``
  (an enum of integers); it becomes a uint32 field;
- otherwise by the field's ``type``: ``boolean``; ``string`` with no
  ``contentEncoding`` or ``base64``; ``number`` or ``integer`` (float64);
  ``object`` (parsed the same way, recursively); ``array`` whose ``items``
  has type ``boolean``, ``string`` (no ``contentEncoding``), ``number``,
  ``integer`` or ``object`` (recursively); anything else (``null``, a list
  of types such as ``["number", "string"]``, no ``type`` at all, as an
  ``enum`` without ``type`` has) throws "Unsupported type".

It returns the datatypes Foxglove builds: ``{type name: [(field, kind, is_array,
nested type name)]}``.  `check_message` then checks that a message has, in
each field, a value of the type its datatype says (what Foxglove's panels and
message paths read): booleans, strings, numbers (``null`` only where the
message lists the value under ``nonfinite``, bsrtrack's encoding of NaN and
infinity), objects and arrays of these; a field the schema does not name is
an error too, except in objects declared with no properties (free dicts).
"""

import json


class FoxgloveSchemaError(ValueError):
    """What ``parseJsonSchema`` would throw."""


def parse_json_schema(schema, root_name):
    """Datatypes of ``schema`` as Foxglove builds them; raises `FoxgloveSchemaError`."""
    datatypes = {}

    def add(sub, type_name, key_path):
        if sub.get("type") != "object":
            raise FoxgloveSchemaError(
                f'Expected "type": "object" for schema {type_name}, got '
                f'{json.dumps(sub.get("type"))}')
        props = sub.get("properties")
        if not isinstance(props, dict):
            raise FoxgloveSchemaError("Cannot convert undefined or null to object "
                                      f"({type_name} has no properties)")
        fields = []
        for name, field in props.items():
            path = ".".join([*key_path, name])
            if isinstance(field.get("oneOf"), list):
                if all(isinstance(alt.get("const"), (int, float))
                       and not isinstance(alt.get("const"), bool) for alt in field["oneOf"]):
                    fields.append((name, "uint32", False, None))
                    continue
                raise FoxgloveSchemaError(
                    f"Unsupported type for {path}: oneOf alternatives must have number values")
            kind = field.get("type")
            if not isinstance(kind, str):
                raise FoxgloveSchemaError(f"Unsupported type {json.dumps(kind)} for {path}")
            if kind == "boolean":
                fields.append((name, "bool", False, None))
            elif kind == "string":
                enc = field.get("contentEncoding")
                if enc is None:
                    fields.append((name, "string", False, None))
                elif enc == "base64":
                    fields.append((name, "uint8", True, None))
                else:
                    raise FoxgloveSchemaError(f"Unsupported contentEncoding {enc!r} in {path}")
            elif kind in ("number", "integer"):
                fields.append((name, "float64", False, None))
            elif kind == "object":
                nested = f"{type_name}.{name}"
                add(field, nested, [*key_path, name])
                fields.append((name, "complex", False, nested))
            elif kind == "array":
                items = field.get("items")
                if not isinstance(items, dict):
                    raise FoxgloveSchemaError(f"Cannot read properties of undefined (reading "
                                              f"'type') for array {path}")
                ikind = items.get("type")
                if ikind == "boolean":
                    fields.append((name, "bool", True, None))
                elif ikind == "string":
                    if items.get("contentEncoding") is not None:
                        raise FoxgloveSchemaError(f"Unsupported contentEncoding for array item "
                                                  f"{path}")
                    fields.append((name, "string", True, None))
                elif ikind in ("number", "integer"):
                    fields.append((name, "float64", True, None))
                elif ikind == "object":
                    nested = f"{type_name}.{name}"
                    add(items, nested, [*key_path, name])
                    fields.append((name, "complex", True, nested))
                else:
                    raise FoxgloveSchemaError(
                        f"Unsupported type {json.dumps(ikind)} for array item {path}")
            else:
                raise FoxgloveSchemaError(f"Unsupported type {json.dumps(kind)} for {path}")
        datatypes[type_name] = fields

    add(schema, root_name, [])
    return datatypes


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_message(datatypes, root_name, message):
    """Raise AssertionError naming the first field of ``message`` (the decoded JSON of
    one message) that does not have the type its datatype says."""
    listed = {e.rpartition("=")[0] for e in message.get("nonfinite", [])}

    def scalar(kind, v, pointer):
        if kind == "bool":
            assert isinstance(v, bool), f"{pointer}: {v!r} is not a boolean"
        elif kind == "string":
            assert isinstance(v, str), f"{pointer}: {v!r} is not a string"
        elif kind in ("float64", "uint32"):
            assert _number(v) or (v is None and pointer in listed), \
                f"{pointer}: {v!r} is not a number (nor a listed non-finite value)"
        elif kind == "uint8":  # base64 text
            assert isinstance(v, str), f"{pointer}: {v!r} is not base64 text"

    def walk(type_name, obj, pointer):
        assert isinstance(obj, dict), f"{pointer or '/'}: {obj!r} is not an object"
        fields = {f[0]: f for f in datatypes[type_name]}
        if not fields:
            return  # a free dict: Foxglove shows it raw
        for key, v in obj.items():
            assert key in fields, f"{pointer}/{key}: not in the schema {type_name}"
            _, kind, is_array, nested = fields[key]
            p = f"{pointer}/{key}"
            if is_array and kind != "uint8":
                assert isinstance(v, list), f"{p}: {v!r} is not an array"
                for i, item in enumerate(v):
                    if kind == "complex":
                        walk(nested, item, f"{p}/{i}")
                    else:
                        scalar(kind, item, f"{p}/{i}")
            elif kind == "complex":
                walk(nested, v, p)
            else:
                scalar(kind, v, p)

    walk(root_name, message, "")
