"""A websocket client speaking viser's wire format, as its browser client does: frames of
[8-byte msgpack size][8-byte zstd size][zstd msgpack][aligned binary buffers] in, plain
msgpack messages out."""

from __future__ import annotations

import time

import msgspec
import numpy as np
import viser
import websockets.sync.client
import zstandard


def _resolve(value, buffers):
    if isinstance(value, dict):
        if "__binary_index" in value and "dtype" in value:
            array = np.frombuffer(buffers[value["__binary_index"]], dtype=value["dtype"])
            return array.reshape(value["shape"]) if "shape" in value else array
        return {k: _resolve(v, buffers) for k, v in value.items()}
    if isinstance(value, list):
        return [_resolve(v, buffers) for v in value]
    return value


def decode_frame(frame: bytes) -> list[dict]:
    size, compressed = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
    payload = msgspec.msgpack.decode(zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed],
                                                                              max_output_size=size))
    offset, buffers = 16 + compressed, []
    for length in payload["binaryBufferLengths"]:
        offset += (8 - offset % 8) % 8
        buffers.append(frame[offset:offset + length])
        offset += length
    return [_resolve(m, buffers) for m in payload["messages"]]


class ViserClient:
    def __init__(self, port: int | None = None, url: str | None = None):
        self.ws = websockets.sync.client.connect(url or f"ws://127.0.0.1:{port}",
                                                 subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
        self.messages: list[dict] = []
        # a browser reports its camera first; viser counts a client as connected from then on
        self.send({"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 0.6],
                   "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 600, "image_width": 800,
                   "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 1.0, 0.0]})

    def receive(self, quiet_s: float = 1.0, limit_s: float = 20.0) -> list[dict]:
        """Messages until the server has been quiet for ``quiet_s``."""
        got, deadline = [], time.monotonic() + limit_s
        while time.monotonic() < deadline:
            try:
                got += decode_frame(self.ws.recv(timeout=quiet_s))
            except TimeoutError:
                break
        self.messages += got
        return got

    def send(self, message: dict) -> None:
        self.ws.send(msgspec.msgpack.encode(message))

    def close(self) -> None:
        self.ws.close()
