"""Drives the server with PyPI's openpi-client exactly as openpi's evaluators do: connect (with
an API key), read the metadata, `infer(obs)` with a LIBERO-style observation. Prints the actions
as JSON for the Rust test to compare."""

import json
import sys

import numpy as np
from openpi_client import websocket_client_policy

from common import test_image

host, port, api_key = sys.argv[1], int(sys.argv[2]), sys.argv[3]
client = websocket_client_policy.WebsocketClientPolicy(host=host, port=port, api_key=api_key)
meta = client.get_server_metadata()
for key in ("env", "ckpt_path", "action_chunk_size", "available_unnorm_keys", "default_unnorm_key",
            "training_data_mix", "training_obs_image_size", "eval_image_contract", "action_keys", "state_keys"):
    assert key in meta, f"metadata lacks {key}: {sorted(meta)}"
assert meta["action_chunk_size"] == 8, meta
assert meta["available_unnorm_keys"] == ["franka", "widowx"], meta

obs = {
    "observation/image": test_image(1),
    "observation/wrist_image": test_image(2),
    "prompt": "pick up the block",
    "unnorm_key": "franka",
}
out = client.infer(obs)
actions = out["actions"]
assert isinstance(actions, np.ndarray), type(actions)
assert actions.shape == (8, 7), actions.shape
assert actions.dtype == np.float32, actions.dtype
timing = out["server_timing"]
assert timing["infer_ms"] > 0, timing
# The connection stays usable after an error reply (unknown embodiment).
bad = client.infer({**obs, "unnorm_key": "ur5"})
assert bad["ok"] is False and "ur5" in bad["error"]["message"], bad
again = client.infer(obs)["actions"]
assert np.array_equal(again, actions)
print(json.dumps({"actions": actions.tolist(), "infer_ms": timing["infer_ms"]}))
