"""A LeRobot v3.0 dataset writer for the LIBERO expert's episodes, in the layout LeRobot's LIBERO
datasets use: `observation.images.image` (agent view) and `observation.images.wrist_image`
(upright HxWx3 uint8, PNG `image` features, what `LeRobotDataset.create(use_videos=False)`
records), `observation.state` (8: eef xyz, eef axis-angle, two gripper joints), `action` (7: delta
xyz, delta axis-angle, gripper; its convention named in `info.json`'s action names), one task
string per episode.

Files (as starvla-data's Rust writer and lerobot 0.6.1 write them, one data file):
`meta/info.json`, `meta/tasks.parquet` (pandas index `task`), `meta/episodes/chunk-000/file-000.parquet`,
`meta/stats.json`, `data/chunk-000/file-000.parquet` (one row group per episode, written as the
episodes come, so memory holds one episode). Needs pyarrow, numpy and OpenCV (PNG encoding);
read back with `starvla-data verify DIR` or lerobot's `LeRobotDataset`."""

from __future__ import annotations

import json
import os
from typing import List, Sequence, Tuple

import numpy as np

STATE_NAMES = ["eef_x", "eef_y", "eef_z", "eef_axis_angle_x", "eef_axis_angle_y", "eef_axis_angle_z", "gripper_qpos_left", "gripper_qpos_right"]
ACTION_NAMES = ["dx", "dy", "dz", "droll", "dpitch", "dyaw"]
GRIPPER_NAMES = {"open1": "gripper_1_open_0_closed", "env": "gripper_-1_open_+1_closed"}
CAMERAS = ("observation.images.image", "observation.images.wrist_image")


def _png(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img[:, :, ::-1]))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _numeric_stats(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    out = {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(), "std": x.std(0).tolist(), "count": [int(x.shape[0])]}
    for name, q in (("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)):
        out[name] = np.quantile(x, q, axis=0).tolist()
    return out


def _image_stats(hist: np.ndarray) -> dict:
    """LeRobot's image statistics (values in [0, 1], shape [3, 1, 1]) from exact per-channel histograms."""
    vals = np.arange(256) / 255.0
    nest = lambda v: [[[float(c)]] for c in v]  # noqa: E731
    count = int(hist[0].sum())
    mean = (hist * vals).sum(1) / max(count, 1)
    std = np.sqrt((hist * (vals[None, :] - mean[:, None]) ** 2).sum(1) / max(count, 1))
    cum = np.cumsum(hist, axis=1)

    def order(c, k):
        return float(np.searchsorted(cum[c], k, side="right")) / 255.0

    def quant(c, q):
        h = (max(count, 1) - 1) * q
        lo, hi = int(np.floor(h)), int(np.ceil(h))
        a = order(c, lo)
        return a + (h - lo) * (order(c, hi) - a)

    out = {
        "min": nest([np.flatnonzero(hist[c])[0] / 255.0 if hist[c].any() else 0.0 for c in range(3)]),
        "max": nest([np.flatnonzero(hist[c])[-1] / 255.0 if hist[c].any() else 0.0 for c in range(3)]),
        "mean": nest(mean),
        "std": nest(std),
        "count": [count // max(1, 1)],
    }
    for name, q in (("q01", 0.01), ("q10", 0.10), ("q50", 0.50), ("q90", 0.90), ("q99", 0.99)):
        out[name] = nest([quant(c, q) for c in range(3)])
    return out


class LeRobotWriter:
    def __init__(self, root: str, fps: int, image_size: int, robot_type: str = "panda", gripper: str = "open1"):
        import pyarrow as pa

        if gripper not in GRIPPER_NAMES:
            raise ValueError(f"gripper convention {gripper!r}: expected one of {', '.join(GRIPPER_NAMES)}")
        self.gripper = gripper

        if os.path.exists(os.path.join(root, "meta", "info.json")):
            raise FileExistsError(f"{root} already holds a dataset (meta/info.json): choose a new folder")
        self.pa = pa
        self.root, self.fps, self.size, self.robot_type = root, fps, image_size, robot_type
        os.makedirs(os.path.join(root, "data", "chunk-000"), exist_ok=True)
        os.makedirs(os.path.join(root, "meta", "episodes", "chunk-000"), exist_ok=True)
        self.tasks: List[str] = []
        self.episodes: List[dict] = []
        self.total_frames = 0
        self.states, self.actions = [], []
        self.hist = {c: np.zeros((3, 256), dtype=np.int64) for c in CAMERAS}
        self.frames_per_camera = 0
        image = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
        self.schema = pa.schema([
            (CAMERAS[0], image), (CAMERAS[1], image),
            ("observation.state", pa.list_(pa.float32(), 8)), ("action", pa.list_(pa.float32(), 7)),
            ("timestamp", pa.float32()), ("frame_index", pa.int64()), ("episode_index", pa.int64()),
            ("index", pa.int64()), ("task_index", pa.int64()),
        ], metadata={"huggingface": json.dumps({"info": {"features": {
            CAMERAS[0]: {"_type": "Image"}, CAMERAS[1]: {"_type": "Image"},
            "observation.state": {"feature": {"dtype": "float32", "_type": "Value"}, "length": 8, "_type": "List"},
            "action": {"feature": {"dtype": "float32", "_type": "Value"}, "length": 7, "_type": "List"},
            "timestamp": {"dtype": "float32", "_type": "Value"}, "frame_index": {"dtype": "int64", "_type": "Value"},
            "episode_index": {"dtype": "int64", "_type": "Value"}, "index": {"dtype": "int64", "_type": "Value"},
            "task_index": {"dtype": "int64", "_type": "Value"}}}})})
        self._data = None

    @property
    def total_episodes(self) -> int:
        return len(self.episodes)

    def add_episode(self, frames: Sequence[Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], task: str) -> None:
        """`frames[i]` = (agent-view image, wrist image, 8-D state, 7-D action) of step i."""
        import pyarrow.parquet as pq

        pa = self.pa
        if not frames:
            raise ValueError("an episode needs at least one frame")
        for i, (a, w, s, act) in enumerate(frames):
            for name, img in (("agent-view", a), ("wrist", w)):
                if img.shape != (self.size, self.size, 3) or img.dtype != np.uint8:
                    raise ValueError(f"frame {i}: {name} image is {img.shape} {img.dtype}, expected ({self.size}, {self.size}, 3) uint8")
            if np.shape(s) != (8,) or np.shape(act) != (7,):
                raise ValueError(f"frame {i}: state {np.shape(s)} / action {np.shape(act)}, expected (8,) / (7,)")
        if task not in self.tasks:
            self.tasks.append(task)
        ti = self.tasks.index(task)
        ep, n, start = len(self.episodes), len(frames), self.total_frames
        cols = {c: [] for c in CAMERAS}
        for a, w, _, _ in frames:
            for c, img in zip(CAMERAS, (a, w)):
                cols[c].append({"bytes": _png(img), "path": None})
                for ch in range(3):
                    self.hist[c][ch] += np.bincount(img[:, :, ch].ravel(), minlength=256)
        state = np.stack([f[2] for f in frames]).astype(np.float32)
        action = np.stack([f[3] for f in frames]).astype(np.float32)
        table = pa.table({
            CAMERAS[0]: pa.array(cols[CAMERAS[0]], type=self.schema.field(CAMERAS[0]).type),
            CAMERAS[1]: pa.array(cols[CAMERAS[1]], type=self.schema.field(CAMERAS[1]).type),
            "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(state.ravel(), pa.float32()), 8),
            "action": pa.FixedSizeListArray.from_arrays(pa.array(action.ravel(), pa.float32()), 7),
            "timestamp": pa.array((np.arange(n) / self.fps).astype(np.float32)),
            "frame_index": pa.array(np.arange(n, dtype=np.int64)),
            "episode_index": pa.array(np.full(n, ep, dtype=np.int64)),
            "index": pa.array(np.arange(start, start + n, dtype=np.int64)),
            "task_index": pa.array(np.full(n, ti, dtype=np.int64)),
        }, schema=self.schema)
        if self._data is None:
            self._data = pq.ParquetWriter(os.path.join(self.root, "data", "chunk-000", "file-000.parquet"), self.schema)
        self._data.write_table(table, row_group_size=n)
        self.states.append(state)
        self.actions.append(action)
        self.episodes.append({"episode_index": ep, "tasks": [task], "length": n, "from": start})
        self.total_frames += n

    def finalize(self) -> None:
        import pyarrow.parquet as pq

        pa = self.pa
        if not self.episodes:
            raise RuntimeError(f"no episode was recorded into {self.root}: nothing to finalize")
        self._data.close()
        self._data = None
        eps = self.episodes
        pq.write_table(pa.table({
            "episode_index": pa.array([e["episode_index"] for e in eps], pa.int64()),
            "tasks": pa.array([e["tasks"] for e in eps], pa.list_(pa.string())),
            "length": pa.array([e["length"] for e in eps], pa.int64()),
            "data/chunk_index": pa.array([0] * len(eps), pa.int64()),
            "data/file_index": pa.array([0] * len(eps), pa.int64()),
            "dataset_from_index": pa.array([e["from"] for e in eps], pa.int64()),
            "dataset_to_index": pa.array([e["from"] + e["length"] for e in eps], pa.int64()),
            "meta/episodes/chunk_index": pa.array([0] * len(eps), pa.int64()),
            "meta/episodes/file_index": pa.array([0] * len(eps), pa.int64()),
        }), os.path.join(self.root, "meta", "episodes", "chunk-000", "file-000.parquet"))
        pandas_meta = {
            "index_columns": ["task"],
            "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
                        {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None}],
            "attributes": {}, "creator": {"library": "starvla examples/libero", "version": "0.1.0"}, "pandas_version": "2.3.3",
        }
        tasks = pa.table({"task_index": pa.array(range(len(self.tasks)), pa.int64()), "task": pa.array(self.tasks, pa.string())})
        pq.write_table(tasks.replace_schema_metadata({"pandas": json.dumps(pandas_meta)}), os.path.join(self.root, "meta", "tasks.parquet"))
        n = self.total_frames
        ep_index = np.concatenate([np.full(e["length"], e["episode_index"]) for e in eps])
        frame_index = np.concatenate([np.arange(e["length"]) for e in eps])
        task_index = np.concatenate([np.full(e["length"], self.tasks.index(e["tasks"][0])) for e in eps])
        stats = {
            "observation.state": _numeric_stats(np.concatenate(self.states)),
            "action": _numeric_stats(np.concatenate(self.actions)),
            "timestamp": _numeric_stats((frame_index / self.fps).astype(np.float32)),
            "frame_index": _numeric_stats(frame_index), "episode_index": _numeric_stats(ep_index),
            "index": _numeric_stats(np.arange(n)), "task_index": _numeric_stats(task_index),
        }
        for c in CAMERAS:
            stats[c] = _image_stats(self.hist[c])
        with open(os.path.join(self.root, "meta", "stats.json"), "w") as f:
            json.dump(stats, f, indent=2)
        img_feature = {"dtype": "image", "shape": [self.size, self.size, 3], "names": ["height", "width", "channels"]}
        scalar = lambda dt: {"dtype": dt, "shape": [1], "names": None}  # noqa: E731
        info = {
            "codebase_version": "v3.0", "robot_type": self.robot_type, "total_episodes": len(eps), "total_frames": n,
            "total_tasks": len(self.tasks), "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200,
            "fps": self.fps, "splits": {"train": f"0:{len(eps)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet", "video_path": None,
            "features": {
                CAMERAS[0]: img_feature, CAMERAS[1]: dict(img_feature),
                "observation.state": {"dtype": "float32", "shape": [8], "names": STATE_NAMES},
                "action": {"dtype": "float32", "shape": [7], "names": ACTION_NAMES + [GRIPPER_NAMES[self.gripper]]},
                "timestamp": scalar("float32"), "frame_index": scalar("int64"), "episode_index": scalar("int64"),
                "index": scalar("int64"), "task_index": scalar("int64"),
            },
        }
        with open(os.path.join(self.root, "meta", "info.json"), "w") as f:
            json.dump(info, f, indent=2)
