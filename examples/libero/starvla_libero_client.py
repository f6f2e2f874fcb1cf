"""LIBERO evaluation against starvla-serve (LIBERO's published protocol): agentview + wrist images rotated 180
degrees and resized to 224, order [primary, wrist]; a new chunk every `action_chunk_size` steps,
executed open loop; gripper open > 0.5 -> -1 else +1; 10 settle steps at the start.

    python examples/libero/starvla_libero_client.py --port 10093 --task-suite libero_spatial
    python examples/libero/starvla_libero_client.py --port 10093 --fake-env --steps 20   # no simulator

The official LIBERO package (`libero`) is needed for real episodes; `--fake-env` feeds random
observations of the same layout, to check the connection and the adapter."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "common"))
from starvla_client import ChunkExecutor, connect, gripper_libero, resize_rgb, rotate180, server_arguments  # noqa: E402

SETTLE_STEPS = 10
DUMMY_ACTION = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]
MAX_STEPS = {"libero_spatial": 220, "libero_object": 280, "libero_goal": 300, "libero_10": 520, "libero_90": 400}


def images_from_obs(obs):
    return [resize_rgb(rotate180(obs["agentview_image"])), resize_rgb(rotate180(obs["robot0_eye_in_hand_image"]))]


def to_env_action(a):
    a = np.asarray(a, dtype=np.float64).copy()
    a[-1] = gripper_libero(a[-1])
    return a


class FakeEnv:
    """Observations of LIBERO's layout (256x256 renders) and no physics."""

    def __init__(self, seed=0):
        self.rng = np.random.default_rng(seed)

    def reset(self):
        return self._obs()

    def _obs(self):
        img = lambda: self.rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)  # noqa: E731
        return {"agentview_image": img(), "robot0_eye_in_hand_image": img()}

    def step(self, action):
        assert len(action) == 7 and action[-1] in (-1.0, 1.0), action
        return self._obs(), 0.0, False, {}


def run_episode(client, env, instruction, max_steps):
    executor = ChunkExecutor(client.action_chunk_size)
    obs = env.reset()
    for _ in range(SETTLE_STEPS):
        obs, _, _, _ = env.step(DUMMY_ACTION)
    done = False
    for _ in range(max_steps):
        current = obs
        action = executor.step(lambda: client.predict([images_from_obs(current)], [instruction])[0])
        obs, _, done, _ = env.step(to_env_action(action))
        if done:
            break
    return done, executor.queries


def main():
    p = server_arguments(__doc__)
    p.add_argument("--task-suite", default="libero_spatial")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--steps", type=int, default=None)
    args = p.parse_args()
    client = connect(args)
    if args.fake_env:
        done, queries = run_episode(client, FakeEnv(), "pick up the black bowl", args.steps or 20)
        print(f"fake episode: success={done} queries={queries}")
        return
    from libero.libero import benchmark, get_libero_path  # the official evaluator
    from libero.libero.envs import OffScreenRenderEnv

    suite = benchmark.get_benchmark_dict()[args.task_suite]()
    total, successes = 0, 0
    for t in range(suite.n_tasks):
        task = suite.get_task(t)
        bddl = os.path.join(get_libero_path("bddl_files"), task.problem_folder, task.bddl_file)
        env = OffScreenRenderEnv(bddl_file_name=bddl, camera_heights=256, camera_widths=256)
        inits = suite.get_task_init_states(t)
        for e in range(args.episodes):
            env.reset()
            env.set_init_state(inits[e % len(inits)])

            class Wrapped:
                def reset(self_inner):
                    return env.env._get_observations()

                def step(self_inner, a):
                    return env.step(a)

            done, _ = run_episode(client, Wrapped(), task.language, args.steps or MAX_STEPS[args.task_suite])
            total += 1
            successes += int(done)
            print(f"task {t} episode {e}: success={done} ({successes}/{total})", flush=True)
        env.close()
    print(f"success rate {successes / max(total, 1):.3f} over {total} episodes")


if __name__ == "__main__":
    main()
