"""The JSON Schema (draft 2020-12) of every message, from msgspec.json.schema, made self-contained: an MCAP
recording stores each one beside its channel, and a reader should need nothing else."""

from __future__ import annotations

import copy
import json
from typing import Any

import msgspec

from fallin.agents.wire.contract import WIRE_VERSION, WireError, show
from fallin.agents.wire.messages import MESSAGE_TYPES
from fallin.agents.wire.params import LEFT_OUT_WHEN, PARAM_TYPES

_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_REF = "#/$defs/"


def _inline(node: Any, defs: dict[str, Any]) -> Any:
    """`node` with every $ref replaced by its definition, and every object's fields all required: on the
    wire a field with a Python default is written, and must be, like any other."""
    if isinstance(node, list):
        return [_inline(item, defs) for item in node]
    if not isinstance(node, dict):
        return node
    if "$ref" in node:
        return _inline(defs[node["$ref"].removeprefix(_REF)], defs)
    out = {key: _inline(value, defs) for key, value in node.items() if key not in ("title", "default")}
    if out.get("type") == "object" and "properties" in out:
        # The controller parameters leave out a field that has its default (fallin.agents.wire.params), so that field is
        # optional there, with its default; every other field is required.
        optional = LEFT_OUT_WHEN if set(out["properties"]) == set(PARAM_TYPES) else {}
        for name, value in optional.items():
            out["properties"][name]["default"] = value
        out["required"] = [name for name in out["properties"] if name not in optional]
    return out


def _message_schema(name: str, cls: type, defs: dict[str, Any]) -> dict[str, Any]:
    body = _inline(defs[cls.__name__], defs)
    fields = {key: value for key, value in body["properties"].items() if key != "type"}
    doc = (cls.__doc__ or "").strip().split("\n\n")[0]
    return {
        "$schema": _DIALECT,
        "$id": f"urn:fallin:wire:v{WIRE_VERSION}:{name}",
        "title": f"fallin.{name}",
        "description": " ".join(doc.split()),
        "type": "object",
        "properties": {"v": {"type": "integer", "const": WIRE_VERSION}, "type": {"type": "string", "const": name}}
        | fields,
        "required": ["v", "type", *fields],
        "additionalProperties": False,
    }


def _schemas() -> dict[str, dict[str, Any]]:
    _, defs = msgspec.json.schema_components(MESSAGE_TYPES.values())
    return {name: _message_schema(name, cls, defs) for name, cls in MESSAGE_TYPES.items()}


SCHEMAS: dict[str, dict[str, Any]] = _schemas()
"""Type name -> JSON Schema (draft 2020-12) of the payload `encode` emits for it."""


def schema_for(type_name: str) -> dict[str, Any]:
    """A copy of the JSON Schema of a message type; WireError for an unknown type name."""
    if type_name not in SCHEMAS:
        raise WireError(f"unknown message type {show(type_name)}")
    return copy.deepcopy(SCHEMAS[type_name])


def schema_bytes(type_name: str) -> bytes:
    """The JSON Schema of a message type as compact UTF-8 JSON (for an MCAP schema, encoding "jsonschema")."""
    return json.dumps(schema_for(type_name), separators=(",", ":"), ensure_ascii=False).encode("utf-8")
