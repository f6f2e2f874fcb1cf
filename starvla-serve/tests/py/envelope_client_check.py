"""A StarVLA-style client: websockets + msgpack with the msgpack-numpy hooks, StarVLA's envelope
(`type`, `request_id`, `payload`) and its flat form, ping, an error reply, then more requests on
the same connection. Prints the actions as JSON for the Rust test to compare."""

import json
import sys

import msgpack
import numpy as np
import websockets.sync.client

from common import pack_array, test_image, unpack_array

host, port = sys.argv[1], int(sys.argv[2])
ws = websockets.sync.client.connect(f"ws://{host}:{port}", compression=None, max_size=None)
packer = msgpack.Packer(default=pack_array)


def call(msg):
    ws.send(packer.pack(msg))
    reply = ws.recv()
    assert isinstance(reply, bytes), f"text reply: {reply}"
    return msgpack.unpackb(reply, object_hook=unpack_array)


meta = msgpack.unpackb(ws.recv(), object_hook=unpack_array)
assert meta["env"] == "starvla_policy_server" and meta["action_chunk_size"] == 8, meta

examples = [{"image": [test_image(1), test_image(2)], "lang": "pick up the block"},
            {"image": [test_image(3), test_image(4)], "lang": "touch the left side"}]
r = call({"type": "infer", "request_id": "req-1", "payload": {"examples": examples, "unnorm_key": "widowx"}})
assert r["ok"] is True and r["status"] == "ok" and r["type"] == "inference_result", r
assert r["request_id"] == "req-1", r
acts = r["data"]["actions"]
assert acts.shape == (2, 8, 7) and acts.dtype == np.float32, (acts.shape, acts.dtype)
assert r["server_timing"]["infer_ms"] > 0

# StarVLA's own server takes the keys flat (type and request_id beside examples).
flat = call({"type": "predict_action", "request_id": 7, "examples": examples, "unnorm_key": "widowx"})
assert flat["request_id"] == 7 and np.array_equal(flat["data"]["actions"], acts), flat

assert call({"type": "ping", "request_id": "p"})["type"] == "ping"

err = call({"type": "infer", "request_id": "bad", "payload": {"examples": [{"image": [test_image(1).astype(np.float32)], "lang": "x"}]}})
assert err["ok"] is False and err["status"] == "error" and err["request_id"] == "bad", err
assert "uint8" in err["error"]["message"], err

again = call({"type": "infer", "request_id": "req-2", "payload": {"examples": examples, "unnorm_key": "widowx"}})
assert np.array_equal(again["data"]["actions"], acts)
print(json.dumps({"actions": acts.tolist()}))
