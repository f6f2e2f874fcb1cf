"""RoboCasa GR1 tabletop evaluation against starvla-serve: the GR1 ego-view camera resized to
224, optional state, action chunks executed open loop (a query every `action_chunk_size` steps).
Evaluation protocol (RoboCasa GR1's published one): 24 tasks x 50 rollouts.

    python examples/robocasa_gr1/starvla_robocasa_client.py --port 10093 --env-name gr1_unified/PnPCupToDrawerClose_GR1ArmsAndWaistFourierHands_Env
    python examples/robocasa_gr1/starvla_robocasa_client.py --port 10093 --fake-env --steps 20

Real rollouts need robocasa (GR1 tabletop tasks) and gymnasium."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "common"))
from starvla_client import ChunkExecutor, connect, resize_rgb, server_arguments  # noqa: E402

IMAGE_KEY = "video.ego_view"


def run_episode(client, env, steps, use_state):
    executor = ChunkExecutor(client.action_chunk_size)
    obs, _ = env.reset()
    for _ in range(steps):
        current = obs
        instruction = current.get("annotation.human.action.task_description", "")
        if isinstance(instruction, (list, tuple)):
            instruction = instruction[0]
        states = None
        if use_state:
            keys = sorted(k for k in current if k.startswith("state."))
            states = [np.concatenate([np.ravel(current[k]) for k in keys]).astype(np.float32)]
        action = executor.step(lambda: client.predict([[resize_rgb(np.asarray(current[IMAGE_KEY]).reshape(-1, *np.shape(current[IMAGE_KEY])[-3:])[-1])]], [instruction], states)[0])
        obs, _, done, truncated, info = env.step(action)
        if done or truncated:
            return bool(info.get("success", done)), executor.queries
    return False, executor.queries


class FakeEnv:
    def __init__(self):
        self.rng = np.random.default_rng(0)

    def _obs(self):
        return {IMAGE_KEY: self.rng.integers(0, 256, (1, 256, 256, 3), dtype=np.uint8),
                "annotation.human.action.task_description": ["pick the cup and place it in the drawer"],
                "state.left_arm": np.zeros(7), "state.right_arm": np.zeros(7)}

    def reset(self):
        return self._obs(), {}

    def step(self, action):
        return self._obs(), 0.0, False, False, {}


def main():
    p = server_arguments(__doc__)
    p.add_argument("--env-name", default="gr1_unified/PnPCupToDrawerClose_GR1ArmsAndWaistFourierHands_Env")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--steps", type=int, default=720)
    p.add_argument("--use-state", action="store_true")
    args = p.parse_args()
    client = connect(args)
    if args.fake_env:
        ok, q = run_episode(client, FakeEnv(), args.steps, args.use_state)
        print(f"fake episode: success={ok} queries={q}")
        return
    import gymnasium as gym
    import robocasa  # noqa: F401  (registers the GR1 tabletop environments)

    env = gym.make(args.env_name)
    successes = 0
    for e in range(args.episodes):
        ok, _ = run_episode(client, env, args.steps, args.use_state)
        successes += int(ok)
        print(f"rollout {e}: success={ok} ({successes}/{e + 1})", flush=True)


if __name__ == "__main__":
    main()
