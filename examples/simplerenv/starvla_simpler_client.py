"""SimplerEnv evaluation against starvla-serve (SimplerEnv's published protocol): query every step, ensemble the
overlapping chunks with `AdaptiveEnsembler` (alpha 0.1; horizon 7 for bridge/WidowX, 2 for the
Google robot), rotation deltas Euler -> axis-angle, gripper `2 * (open > 0.5) - 1` on bridge and a
relative, sticky (10 steps) gripper on the Google robot.

    python examples/simplerenv/starvla_simpler_client.py --port 10093 --robot widowx --task widowx_spoon_on_towel
    python examples/simplerenv/starvla_simpler_client.py --port 10093 --fake-env --steps 5

Real episodes need SimplerEnv (`simpler_env`, ManiSkill2 real2sim) installed."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "common"))
from starvla_client import AdaptiveEnsembler, StickyGripper, connect, euler_to_axis_angle, gripper_bridge, resize_rgb, server_arguments  # noqa: E402

HORIZON = {"widowx": 7, "google_robot": 2}


class SimplerAdapter:
    def __init__(self, client, robot):
        self.client = client
        self.robot = robot
        self.ensembler = AdaptiveEnsembler(HORIZON[robot], 0.1)
        self.sticky = StickyGripper(10)

    def reset(self):
        self.ensembler.reset()
        self.sticky.reset()

    def act(self, image, instruction):
        chunk = self.client.predict([[resize_rgb(image)]], [instruction])[0]
        a = self.ensembler.ensemble_action(chunk)
        world_vector, rot = a[:3], euler_to_axis_angle(*a[3:6])
        if self.robot == "widowx":
            grip = gripper_bridge(a[6])
        else:
            grip = self.sticky(a[6])
        return np.concatenate([world_vector, rot, [grip]])


class FakeEnv:
    def __init__(self):
        self.rng = np.random.default_rng(0)

    def reset(self):
        return self.rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)

    def step(self, action):
        assert action.shape == (7,)
        return self.reset(), 0.0, False, {}


def main():
    p = server_arguments(__doc__)
    p.add_argument("--robot", choices=sorted(HORIZON), default="widowx")
    p.add_argument("--task", default="widowx_spoon_on_towel")
    p.add_argument("--episodes", type=int, default=24)
    p.add_argument("--steps", type=int, default=120)
    args = p.parse_args()
    adapter = SimplerAdapter(connect(args), args.robot)
    if args.fake_env:
        env, instruction = FakeEnv(), "put the spoon on the towel"
        img = env.reset()
        for _ in range(args.steps):
            img, *_ = env.step(adapter.act(img, instruction))
        print(f"fake episode: {args.steps} steps")
        return
    import simpler_env  # the official evaluator
    from simpler_env.utils.env.observation_utils import get_image_from_maniskill2_obs_dict

    env = simpler_env.make(args.task)
    successes = 0
    for e in range(args.episodes):
        obs, _ = env.reset()
        adapter.reset()
        instruction = env.get_language_instruction()
        done = truncated = False
        info = {}
        while not (done or truncated):
            action = adapter.act(get_image_from_maniskill2_obs_dict(env, obs), instruction)
            obs, _, done, truncated, info = env.step(action)
        successes += int(info.get("success", False))
        print(f"episode {e}: success={info.get('success', False)} ({successes}/{e + 1})", flush=True)


if __name__ == "__main__":
    main()
