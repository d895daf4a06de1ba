"""Queue messages as JSON, never pickle: unpickling runs code, so a worker that unpickled
what it read from Redis would run anything written there by whoever reaches Redis.  Our
one task takes a job id (a string); its message is a huey ``Message`` with a time or None
as its eta, all of which JSON carries."""

from __future__ import annotations

import json
from datetime import datetime

from huey.registry import Message
from huey.serializer import Serializer

_MESSAGE = "huey-message"


def _encode(value):
    if isinstance(value, Message):
        return {_MESSAGE: {name: _encode(getattr(value, name)) for name in Message._fields}}
    if isinstance(value, datetime):
        return {"datetime": value.isoformat()}
    if isinstance(value, (list, tuple)):
        return [_encode(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _encode(v) for k, v in value.items()}
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise TypeError(f"a queue message carries only JSON values, not {type(value).__name__}")


def _decode(value):
    if isinstance(value, dict):
        if _MESSAGE in value:
            fields = {name: _decode(v) for name, v in value[_MESSAGE].items()}
            fields["args"] = tuple(fields["args"] or ())
            return Message(**fields)
        if set(value) == {"datetime"}:
            return datetime.fromisoformat(value["datetime"])
        return {k: _decode(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_decode(v) for v in value]
    return value


class JsonSerializer(Serializer):
    def _serialize(self, data) -> bytes:
        return json.dumps(_encode(data), separators=(",", ":")).encode()

    def _deserialize(self, data: bytes):
        return _decode(json.loads(data))
