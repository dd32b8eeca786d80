"""The real LeRobot (0.4.4) on an automoma export: `LeRobotDataset` loads it offline, a DataLoader
reads every frame (decoding every video frame with PyAV), each video feature has its
statistics, and the frames' images match the feature's shape. Run with the LeRobot venv's
Python. Exits non-zero on the first failed check.

Usage: python lerobot_check.py DATASET_ROOT
"""

import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset


def check(cond, what):
    if not cond:
        print(f"FAILED: {what}", file=sys.stderr)
        sys.exit(1)
    print(f"ok: {what}")


root = sys.argv[1]
ds = LeRobotDataset("automoma/check", root=root, video_backend="pyav")
meta = ds.meta
videos = [k for k, f in meta.features.items() if f["dtype"] == "video"]
check(len(videos) > 0, f"video features {videos}")
check(len(ds) == meta.total_frames, f"{len(ds)} frames, {meta.total_episodes} episodes")
for k in videos + ["observation.state", "observation.environment_state", "action"]:
    check(k in meta.stats and "mean" in meta.stats[k], f"stats.json has {k}")
loader = torch.utils.data.DataLoader(ds, batch_size=32, num_workers=0, shuffle=False)
seen = 0
for batch in loader:
    for k in videos:
        h, w, c = meta.features[k]["shape"]
        img = batch[k]
        if tuple(img.shape[1:]) != (c, h, w) or not (0.0 <= float(img.min()) and float(img.max()) <= 1.0):
            check(False, f"{k}: a batch of {tuple(img.shape)} in [{float(img.min())}, {float(img.max())}]")
    seen += batch["index"].shape[0]
check(seen == len(ds), f"the DataLoader read all {seen} frames, every camera's video decoded")
