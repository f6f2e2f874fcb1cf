"""Thin client side of the starvla policy server (protocol: starvla-serve/README.md), shared by the benchmark
adapters in this folder. Needs numpy, msgpack, websockets and pillow only (see
starvla-serve/PYTHON_REQUIREMENTS.txt); the model runs in the Rust server.

- `PolicyClient`: StarVLA's envelope over websocket + msgpack-numpy, metadata on connect,
  `predict(images_per_example, instruction, state=None)` -> un-normalised actions [B, T, D].
- `server_arguments`, `connect`: the command-line options every client shares.
- Adapters: `rotate180`, `resize_rgb` (Pillow bicubic, as StarVLA's clients), `ChunkExecutor`
  (open-loop chunk execution), `AdaptiveEnsembler`, gripper conventions, Euler -> axis-angle.
"""

from __future__ import annotations

import collections
import itertools
import math
from typing import Optional, Sequence

import msgpack
import numpy as np
import websockets.sync.client
from PIL import Image


def _pack(obj):
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        obj = np.ascontiguousarray(obj)
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def _unpack(obj):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


class ServerError(RuntimeError):
    pass


class PolicyClient:
    """One websocket connection to `starvla-serve`."""

    def __init__(self, host: str = "127.0.0.1", port: int = 10093, api_key: Optional[str] = None,
                 unnorm_key: Optional[str] = None):
        headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
        self._ws = websockets.sync.client.connect(f"ws://{host}:{port}", compression=None, max_size=None,
                                                  additional_headers=headers)
        self._packer = msgpack.Packer(default=_pack)
        self.metadata = self._recv()
        self.unnorm_key = unnorm_key if unnorm_key is not None else self.metadata.get("default_unnorm_key")
        self._ids = itertools.count()

    @property
    def action_chunk_size(self) -> int:
        return int(self.metadata["action_chunk_size"])

    def _recv(self):
        reply = self._ws.recv()
        if isinstance(reply, str):
            raise ServerError(reply)
        return msgpack.unpackb(reply, object_hook=_unpack)

    def predict(self, images: Sequence[Sequence[np.ndarray]], instructions: Sequence[str],
                states: Optional[Sequence[np.ndarray]] = None) -> np.ndarray:
        """`images[b]` = the cameras of example b (uint8 HxWx3, training order). Returns [B, T, D]."""
        examples = []
        for b, (imgs, lang) in enumerate(zip(images, instructions)):
            ex = {"image": [np.asarray(i, dtype=np.uint8) for i in imgs], "lang": lang}
            if states is not None and states[b] is not None:
                ex["state"] = np.asarray(states[b], dtype=np.float32).reshape(1, -1)
            examples.append(ex)
        rid = next(self._ids)
        self._ws.send(self._packer.pack({"type": "infer", "request_id": rid,
                                         "payload": {"examples": examples, "unnorm_key": self.unnorm_key}}))
        reply = self._recv()
        if not reply.get("ok"):
            raise ServerError(reply.get("error", {}).get("message", reply))
        if reply.get("request_id") != rid:
            raise ServerError(f"reply to request {reply.get('request_id')}, expected {rid}")
        return np.asarray(reply["data"]["actions"])

    def close(self):
        self._ws.close()


# ---- image adapters -----------------------------------------------------------------------------

def server_arguments(description: Optional[str] = None) -> "argparse.ArgumentParser":
    """The options every benchmark client shares: where the server is (`--host`, `--port`,
    `--api-key`), which embodiment's statistics un-normalise (`--unnorm-key`) and `--fake-env`
    (a stand-in environment, so a client runs without its simulator)."""
    import argparse

    p = argparse.ArgumentParser(description=description)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=10093)
    p.add_argument("--api-key")
    p.add_argument("--unnorm-key")
    p.add_argument("--fake-env", action="store_true")
    return p


def connect(args) -> PolicyClient:
    """A client for the server `server_arguments` describes."""
    return PolicyClient(args.host, args.port, args.api_key, args.unnorm_key)


def rotate180(img: np.ndarray) -> np.ndarray:
    """LIBERO renders upside down: flip both axes."""
    return np.ascontiguousarray(img[::-1, ::-1])


def resize_rgb(img: np.ndarray, size: int = 224) -> np.ndarray:
    """Pillow bicubic resize to size x size (a no-op when already that size)."""
    img = np.asarray(img, dtype=np.uint8)
    if img.shape[0] == size and img.shape[1] == size:
        return img
    return np.asarray(Image.fromarray(img).resize((size, size), Image.BICUBIC))


# ---- action adapters ----------------------------------------------------------------------------

class ChunkExecutor:
    """Queries the policy every `chunk_size` steps and executes the chunk open loop."""

    def __init__(self, chunk_size: int):
        self.chunk_size = chunk_size
        self._queue: collections.deque = collections.deque()
        self.queries = 0

    def reset(self):
        self._queue.clear()

    def step(self, query):
        """`query()` returns a [T, D] chunk; returns this step's action."""
        if not self._queue:
            chunk = query()
            self.queries += 1
            self._queue.extend(chunk[: self.chunk_size])
        return self._queue.popleft()


class AdaptiveEnsembler:
    """SimplerEnv's ensembling of overlapping chunks: the action for now is the average of every
    past prediction for this step, weighted by exp(alpha * cos_sim(prediction, newest))."""

    def __init__(self, pred_action_horizon: int, adaptive_ensemble_alpha: float = 0.1):
        self.pred_action_horizon = pred_action_horizon
        self.alpha = adaptive_ensemble_alpha
        self.history: collections.deque = collections.deque(maxlen=pred_action_horizon)

    def reset(self):
        self.history.clear()

    def ensemble_action(self, chunk: np.ndarray) -> np.ndarray:
        self.history.append(np.asarray(chunk))
        n = len(self.history)
        # The k-th newest chunk predicted this step at its index k.
        preds = np.stack([c[i] for i, c in zip(range(n - 1, -1, -1), self.history)])
        ref = preds[-1]
        cos = preds @ ref / (np.linalg.norm(preds, axis=1) * np.linalg.norm(ref) + 1e-7)
        w = np.exp(self.alpha * cos)
        w = w / w.sum()
        return (w[:, None] * preds).sum(axis=0)


def gripper_libero(open_prob: float) -> float:
    """LIBERO: model's gripper > 0.5 means open -> -1, else close -> +1."""
    return -1.0 if open_prob > 0.5 else 1.0


def gripper_bridge(open_prob: float) -> float:
    """SimplerEnv WidowX (bridge): 2 * (open > 0.5) - 1."""
    return 2.0 * float(open_prob > 0.5) - 1.0


class StickyGripper:
    """SimplerEnv Google robot: relative gripper action, held for `repeat` steps once it fires."""

    def __init__(self, repeat: int = 10):
        self.repeat = repeat
        self.reset()

    def reset(self):
        self.previous = None
        self.sticky_on = False
        self.count = 0
        self.sticky_action = 0.0

    def __call__(self, open_value: float) -> float:
        rel = 0.0 if self.previous is None else self.previous - open_value
        self.previous = open_value
        if abs(rel) > 0.5 and not self.sticky_on:
            self.sticky_on = True
            self.sticky_action = rel
        if self.sticky_on:
            self.count += 1
            rel = self.sticky_action
        if self.count == self.repeat:
            self.sticky_on = False
            self.count = 0
            self.sticky_action = 0.0
        return rel


def euler_to_axis_angle(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Static-frame xyz Euler angles (transforms3d's `sxyz`) -> axis * angle."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    r = np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])
    angle = math.acos(max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0)))
    if angle < 1e-8:
        return np.zeros(3)
    if math.pi - angle < 1e-6:
        # Near 180 degrees the antisymmetric part vanishes: take the axis from the diagonal.
        axis = np.sqrt(np.maximum((np.diag(r) + 1.0) / 2.0, 0.0))
        axis[1] = math.copysign(axis[1], r[0, 1] + r[1, 0]) if axis[0] > 1e-6 else axis[1]
        axis[2] = math.copysign(axis[2], r[0, 2] + r[2, 0]) if axis[0] > 1e-6 else math.copysign(axis[2], r[1, 2] + r[2, 1])
        return axis / np.linalg.norm(axis) * angle
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (2.0 * math.sin(angle))
    return axis * angle
