"""BEHAVIOR (OmniGibson, R1Pro) evaluation against starvla-serve: head camera first, then the
left and right wrist cameras, resized to 224; proprioceptive state optional; action chunks executed
open loop, a query every `action_chunk_size` steps.

    python examples/behavior/starvla_behavior_client.py --port 10093 --task turning_on_radio
    python examples/behavior/starvla_behavior_client.py --port 10093 --fake-env --steps 20

Real episodes need OmniGibson and the BEHAVIOR-1K challenge assets."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "common"))
from starvla_client import ChunkExecutor, connect, resize_rgb, server_arguments  # noqa: E402

CAMERAS = ["head", "left_wrist", "right_wrist"]


def images_from_obs(obs):
    return [resize_rgb(np.asarray(obs[f"rgb.{c}"])[..., :3]) for c in CAMERAS]


class FakeEnv:
    def __init__(self):
        self.rng = np.random.default_rng(0)

    def reset(self):
        obs = {f"rgb.{c}": self.rng.integers(0, 256, (240, 240, 4), dtype=np.uint8) for c in CAMERAS}
        obs["proprio"] = np.zeros(23, dtype=np.float32)
        return obs

    def step(self, action):
        return self.reset(), 0.0, False, False, {}


def run_episode(client, env, instruction, steps, use_state):
    executor = ChunkExecutor(client.action_chunk_size)
    obs = env.reset()
    for _ in range(steps):
        current = obs
        states = [np.asarray(current["proprio"], dtype=np.float32)] if use_state else None
        action = executor.step(lambda: client.predict([images_from_obs(current)], [instruction], states)[0])
        obs, _, done, truncated, info = env.step(action)
        if done or truncated:
            return bool(info.get("success", False)), executor.queries
    return False, executor.queries


def main():
    p = server_arguments(__doc__)
    p.add_argument("--task", default="turning_on_radio")
    p.add_argument("--instruction", default="turn on the radio")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--use-state", action="store_true")
    args = p.parse_args()
    client = connect(args)
    if args.fake_env:
        ok, q = run_episode(client, FakeEnv(), args.instruction, args.steps, args.use_state)
        print(f"fake episode: success={ok} queries={q}")
        return
    import omnigibson as og  # the official simulator

    env = og.Environment(configs={"task": {"type": "BehaviorTask", "activity_name": args.task}})
    successes = 0

    class Wrapped:
        def reset(self):
            obs, _ = env.reset()
            return obs

        def step(self, a):
            return env.step(a)

    for e in range(args.episodes):
        ok, _ = run_episode(client, Wrapped(), args.instruction, args.steps, args.use_state)
        successes += int(ok)
        print(f"episode {e}: success={ok} ({successes}/{e + 1})", flush=True)


if __name__ == "__main__":
    main()
