"""RoboTwin 2.0 evaluation against starvla-serve: head, left-wrist and right-wrist cameras
resized to 224 (primary first, wrists last), the 14-dim dual-arm joint chunk executed open loop,
a new query every `action_chunk_size` steps. Evaluation protocol (the benchmark's published one): 50 tasks x 100 episodes x
{clean, randomized}.

    python examples/robotwin/starvla_robotwin_client.py --port 10093 --task beat_block_hammer
    python examples/robotwin/starvla_robotwin_client.py --port 10093 --fake-env --steps 20

Real episodes need RoboTwin's `envs` package (run from the RoboTwin checkout)."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "common"))
from starvla_client import ChunkExecutor, connect, resize_rgb, server_arguments  # noqa: E402

CAMERAS = ["head_camera", "left_camera", "right_camera"]


def images_from_obs(obs):
    return [resize_rgb(obs["observation"][c]["rgb"]) for c in CAMERAS]


def state_from_obs(obs):
    return np.asarray(obs["joint_action"]["vector"], dtype=np.float32)


class FakeEnv:
    def __init__(self):
        self.rng = np.random.default_rng(0)

    def get_obs(self):
        cams = {c: {"rgb": self.rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)} for c in CAMERAS}
        return {"observation": cams, "joint_action": {"vector": np.zeros(14)}}

    def take_action(self, action):
        assert len(action) >= 7


def run_episode(client, env, instruction, steps, use_state):
    executor = ChunkExecutor(client.action_chunk_size)
    for _ in range(steps):
        obs = env.get_obs()
        states = [state_from_obs(obs)] if use_state else None
        action = executor.step(lambda: client.predict([images_from_obs(obs)], [instruction], states)[0])
        env.take_action(action)
        if getattr(env, "eval_success", False):
            return True, executor.queries
    return False, executor.queries


def main():
    p = server_arguments(__doc__)
    p.add_argument("--task", default="beat_block_hammer")
    p.add_argument("--setting", choices=["clean", "randomized"], default="clean")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--use-state", action="store_true")
    args = p.parse_args()
    client = connect(args)
    if args.fake_env:
        ok, q = run_episode(client, FakeEnv(), "beat the block with the hammer", args.steps, args.use_state)
        print(f"fake episode: success={ok} queries={q}")
        return
    import importlib

    task_cls = getattr(importlib.import_module(f"envs.{args.task}"), args.task)  # RoboTwin's task modules
    successes = 0
    for e in range(args.episodes):
        env = task_cls()
        env.setup_demo(now_ep_num=e, seed=e, is_test=True, domain_randomization=args.setting == "randomized")
        ok, _ = run_episode(client, env, env.get_instruction(), args.steps, args.use_state)
        env.close_env()
        successes += int(ok)
        print(f"episode {e}: success={ok} ({successes}/{e + 1})", flush=True)


if __name__ == "__main__":
    main()
