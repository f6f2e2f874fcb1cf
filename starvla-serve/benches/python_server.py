"""The Python side of the round-trip benchmark: a websocket + msgpack-numpy policy server of
openpi's design (`openpi/serving/websocket_policy_server.py`: asyncio `websockets` server,
metadata on connect, unpack -> policy -> pack, `server_timing`, `/healthz` via process_request)
with the same model stand-in as the Rust server's `StandInPolicy`, answering StarVLA's envelope.

    python starvla-serve/benches/python_server.py PORT
"""

import asyncio
import http
import sys
import time

import msgpack
import numpy as np
import websockets.asyncio.server as ws_server
import websockets.frames

sys.path.insert(0, __import__("os").path.join(__import__("os").path.dirname(__file__), "..", "tests", "py"))
from common import pack_array, unpack_array  # noqa: E402

HORIZON, DIM = 8, 7


def stand_in(examples):
    """Action (t, d) of example b: mean of image 0's first pixel / 255 + 0.001 * (t * D + d)."""
    ramp = 0.001 * np.arange(HORIZON * DIM, dtype=np.float32).reshape(HORIZON, DIM)
    out = []
    for ex in examples:
        px = ex["image"][0][0, 0].astype(np.float32)
        out.append(px.sum() / (3.0 * 255.0) + ramp)
    return np.stack(out).astype(np.float32)


def health(connection, request):
    if request.path == "/healthz":
        return connection.respond(http.HTTPStatus.OK, "OK\n")
    return None


async def handler(ws):
    packer = msgpack.Packer(default=pack_array)
    await ws.send(packer.pack({"env": "python_openpi_design", "action_chunk_size": HORIZON}))
    while True:
        try:
            msg = msgpack.unpackb(await ws.recv(), object_hook=unpack_array)
            t0 = time.monotonic()
            actions = stand_in(msg["payload"]["examples"])
            infer_ms = (time.monotonic() - t0) * 1e3
            reply = {"status": "ok", "ok": True, "type": "inference_result", "request_id": msg.get("request_id"),
                     "data": {"actions": actions}, "server_timing": {"infer_ms": infer_ms}}
            await ws.send(packer.pack(reply))
        except websockets.ConnectionClosed:
            break
        except Exception as e:  # openpi sends the traceback as text and closes
            await ws.send(repr(e))
            await ws.close(code=websockets.frames.CloseCode.INTERNAL_ERROR, reason="internal error")
            raise


async def main(port):
    async with ws_server.serve(handler, "127.0.0.1", port, compression=None, max_size=None, process_request=health) as server:
        print(f"listening on {port}", flush=True)
        await server.serve_forever()


if __name__ == "__main__":
    asyncio.run(main(int(sys.argv[1])))
