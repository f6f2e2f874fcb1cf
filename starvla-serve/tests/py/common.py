"""Shared by the Python test clients: the deterministic test images (the Rust tests build the
same bytes) and a reader of the msgpack-numpy encoding for clients that do not use openpi's."""

import numpy as np


def test_image(seed: int) -> np.ndarray:
    """224x224x3 uint8 whose byte i is (7 i + seed) mod 256 (row-major HWC)."""
    n = 224 * 224 * 3
    return ((np.arange(n, dtype=np.int64) * 7 + seed) % 256).astype(np.uint8).reshape(224, 224, 3)


def pack_array(obj):
    """msgpack default hook, the same scheme as openpi's / StarVLA's msgpack_numpy."""
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"Unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def unpack_array(obj):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj
