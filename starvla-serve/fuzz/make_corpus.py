"""Writes the seed corpus of the decode_request fuzz target (small valid and broken requests of
every form the server accepts). Run with the serve Python env:
    python starvla-serve/fuzz/make_corpus.py"""

import os

import msgpack
import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus", "decode_request")


def nd(a):
    return {b"__ndarray__": True, b"data": a.tobytes(), b"dtype": a.dtype.str, b"shape": list(a.shape)}


img = np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3)
state = np.array([[0.1, -0.2, 0.3]], dtype=np.float32)
example = {"image": [nd(img), nd(img[::-1].copy())], "lang": "pick up the block", "state": nd(state)}
seeds = {
    "envelope": {"type": "infer", "request_id": "r1", "payload": {"examples": [example], "unnorm_key": "franka"}},
    "flat_starvla": {"type": "predict_action", "request_id": 3, "examples": [example, example], "unnorm_key": None},
    "openpi_obs": {"observation/image": nd(img), "observation/wrist_image": nd(img), "observation/state": nd(state[0]),
                   "prompt": "open the drawer"},
    "ping": {"type": "ping", "request_id": "p"},
    "npgeneric": {"examples": [{"image": nd(img), "lang": "x", "state": [{b"__npgeneric__": True, b"data": 1.5, b"dtype": "<f8"}]}]},
    "stacked_images": {"examples": [{"image": nd(np.stack([img, img])), "lang": "x"}]},
    "big_endian": {"examples": [{"image": [nd(img)], "lang": "x", "state": nd(state.astype(">f8"))}]},
    "float_image": {"examples": [{"image": [nd(img.astype(np.float32))], "lang": "x"}]},
    "unknown_key": {"examples": [{"image": [nd(img)], "lang": "x", "colour": "red"}]},
}
os.makedirs(OUT, exist_ok=True)
for name, msg in seeds.items():
    data = msgpack.packb(msg, use_bin_type=True)
    with open(os.path.join(OUT, name), "wb") as f:
        f.write(data)
with open(os.path.join(OUT, "truncated"), "wb") as f:
    f.write(msgpack.packb(seeds["envelope"], use_bin_type=True)[:57])
print(f"wrote {len(seeds) + 1} seeds to {OUT}")
