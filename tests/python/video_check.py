"""Decodes an automoma dataset's LeRobot videos with PyAV (FFmpeg, what LeRobot's `pyav` backend
uses) and compares them with the renders: every MP4 decodes, each episode's frames lie where
`meta/episodes` says, and each frame that also has a PNG in renders/ matches it within a PSNR
bound. Prints the PSNR and the size per frame. Exits non-zero on the first failed check.

Usage: python3 video_check.py DATASET_DIR MIN_PSNR_DB
"""

import glob
import io
import json
import math
import os
import sys

import av
import numpy as np
import pyarrow.parquet as pq
from PIL import Image


def check(cond, what):
    if not cond:
        print(f"FAILED: {what}", file=sys.stderr)
        sys.exit(1)
    print(f"ok: {what}")


root, min_psnr = sys.argv[1], float(sys.argv[2])
os.chdir(root)

# The stills: (group, episode within the group, frame, camera) -> RGB, from renders/ (episode
# indices there are dataset-wide; meta/episodes maps them to the group's).
stills = {}
for path in sorted(glob.glob("renders/*/*.parquet")):
    group = path.split("/")[1]
    t = pq.read_table(path, columns=["episode_index", "frame_index", "camera", "rgb_png"]).to_pylist()
    for r in t:
        stills[(group, r["episode_index"], r["frame_index"], r["camera"])] = r["rgb_png"]

psnrs, frames, nbytes = [], 0, 0
for info_path in sorted(glob.glob("lerobot/*/meta/info.json")):
    group_dir = os.path.dirname(os.path.dirname(info_path))
    group = os.path.basename(group_dir)
    info = json.load(open(info_path))
    fps = info["fps"]
    videos = [k for k, f in info["features"].items() if f["dtype"] == "video"]
    check(videos, f"{group}: video features {videos}")
    eps = pq.read_table(sorted(glob.glob(f"{group_dir}/meta/episodes/*/*.parquet"))[0]).to_pylist()
    for key in videos:
        cam = key.removeprefix("observation.images.")
        f = info["features"][key]
        check(f["info"]["video.codec"] == "h264" and f["info"]["video.fps"] == fps, f"{key}: h264 at {fps} fps")
        decoded = {}
        for e in eps:
            rel = info["video_path"].format(
                video_key=key, chunk_index=e[f"videos/{key}/chunk_index"], file_index=e[f"videos/{key}/file_index"]
            )
            if rel not in decoded:
                with av.open(os.path.join(group_dir, rel)) as c:
                    s = c.streams.video[0]
                    decoded[rel] = [(fr.pts * s.time_base, fr.to_ndarray(format="rgb24")) for fr in c.decode(s)]
                nbytes += os.path.getsize(os.path.join(group_dir, rel))
                frames += len(decoded[rel])
            got = decoded[rel]
            first = round(e[f"videos/{key}/from_timestamp"] * fps)
            n = e["length"]
            check(first + n <= len(got), f"{rel}: episode {e['episode_index']} frames {first}..{first + n} of {len(got)}")
            # LeRobot looks frames up by timestamp with a 1e-4 s tolerance.
            for t in (0, n - 1):
                pts = float(got[first + t][0])
                want = e[f"videos/{key}/from_timestamp"] + t / fps
                if abs(pts - want) > 1e-4:
                    check(False, f"{rel}: frame {first + t} at {pts} s, expected {want} s")
            h, w = f["shape"][0], f["shape"][1]
            for t in range(n):
                png = stills.get((group, e["automoma_episode_index"], t, cam))
                if png is None:
                    continue
                a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)
                b = got[first + t][1].astype(np.float64)
                if a.shape != b.shape or a.shape[:2] != (h, w):
                    check(False, f"{rel}: frame {first + t} is {b.shape}, the render {a.shape}, the feature {h}x{w}")
                mse = np.mean((a - b) ** 2)
                psnrs.append(99.0 if mse == 0 else 10 * math.log10(255.0**2 / mse))

check(psnrs, f"{len(psnrs)} decoded frames compared with their PNG renders")
worst, mean = min(psnrs), sum(psnrs) / len(psnrs)
print(f"psnr_db min {worst:.2f} mean {mean:.2f}; {frames} frames, {nbytes / max(frames, 1):.0f} bytes per frame")
check(worst >= min_psnr, f"every compared frame's PSNR >= {min_psnr} dB (worst {worst:.2f} dB)")
