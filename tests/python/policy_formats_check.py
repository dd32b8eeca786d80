"""Reads an automoma dataset's robomimic HDF5 (h5py) and DP3 zarr (zarr 2, as DP3's ReplayBuffer
does) exports and checks them against each other and against the steps table: shapes,
episode boundaries, attributes, env_args, states and actions. Exits non-zero on the first
failed check.

Usage: python3 policy_formats_check.py DATASET_DIR
"""

import glob
import json
import os
import sys

import h5py
import numpy as np
import pyarrow.parquet as pq
import zarr


def check(cond, what):
    if not cond:
        print(f"FAILED: {what}", file=sys.stderr)
        sys.exit(1)
    print(f"ok: {what}")


root = sys.argv[1]
os.chdir(root)
card = json.load(open("dataset.json"))
files = sorted(glob.glob("hdf5/*.hdf5"))
check(files, f"robomimic files {files}")
for path in files:
    group = os.path.basename(path)[: -len(".hdf5")]
    steps = pq.read_table(sorted(glob.glob(f"steps/{group}/*.parquet"))).to_pandas()
    with h5py.File(path, "r") as f:
        data = f["data"]
        env = json.loads(data.attrs["env_args"])
        kw = env["env_kwargs"]
        check(env["env_name"] == f"automoma/{group}" and kw["robot"] and kw["objects"] and kw["scenes"],
              f"{path}: env_args names robot {kw['robot']}, objects {kw['objects']}, scenes {kw['scenes']}")
        demos = sorted(data.keys(), key=lambda k: int(k.split("_")[1]))
        check(demos == [f"demo_{i}" for i in range(len(demos))], f"{path}: {len(demos)} demos demo_0..")
        total = 0
        for d in demos:
            g = data[d]
            n = int(g.attrs["num_samples"])
            total += n
            ep = int(g.attrs["automoma_episode_index"])
            s = steps[steps.episode_index == ep].sort_values("frame_index")
            check(len(s) == n, f"{path}/{d}: {n} samples, the steps table has {len(s)}") if d == "demo_0" else None
            joints = np.column_stack([s.base_x_m, s.base_y_m, s.base_yaw_rad, np.stack(s.arm.to_numpy())])
            if not np.allclose(g["obs/robot_joints"][:], joints, atol=1e-6):
                check(False, f"{path}/{d}: obs/robot_joints equal the steps' base and arm")
            if not np.array_equal(g["next_obs/robot_joints"][:-1], g["obs/robot_joints"][1:]):
                check(False, f"{path}/{d}: next_obs is the next frame's obs")
            a = g["actions"][:]
            state = np.column_stack([g["obs/robot_joints"][:], g["obs/gripper"][:]])
            if a.shape != state.shape or not np.array_equal(a[:-1], state[1:]):
                check(False, f"{path}/{d}: actions {a.shape} are the next state")
            if g["rewards"][-1] != 1 or g["dones"][-1] != 1 or g["dones"][:-1].any():
                check(False, f"{path}/{d}: rewards and dones mark the last frame")
            if g["states"].shape[0] != n or g["obs/ee_pose"].shape != (n, 7) or g["obs/handle_pose"].shape != (n, 7):
                check(False, f"{path}/{d}: states, ee_pose, handle_pose shapes")
        check(total == int(data.attrs["total"]), f"{path}: data.attrs['total'] = {total} samples")
    # DP3's zarr store of the same group: the same states and actions, a cloud per frame.
    z = zarr.open(f"zarr/{group}.zarr", mode="r")
    ends = z["meta/episode_ends"][:]
    T = int(ends[-1])
    pc, st, ac = z["data/point_cloud"], z["data/state"], z["data/action"]
    check(pc.shape[0] == T and pc.shape[2] == 6 and st.shape[0] == T and ac.shape == st.shape,
          f"zarr/{group}: point_cloud {pc.shape}, state {st.shape}, action {ac.shape}, {len(ends)} episodes")
    check(len(ends) == len(demos), f"zarr/{group}: as many episodes as the HDF5 file")
    with h5py.File(path, "r") as f:
        start = 0
        for i, d in enumerate(demos):
            g = f["data"][d]
            state = np.column_stack([g["obs/robot_joints"][:], g["obs/gripper"][:]])
            if not np.array_equal(st[start:ends[i]], state) or not np.array_equal(ac[start:ends[i]], g["actions"][:]):
                check(False, f"zarr/{group}: episode {i}'s state and action equal the HDF5 demo's")
            start = int(ends[i])
    cloud = pc[: min(T, 50)]
    check(np.isfinite(cloud).all() and (cloud[..., 3:] >= 0).all() and (cloud[..., 3:] <= 1).all()
          and np.ptp(cloud[..., :3]) > 0.05, f"zarr/{group}: clouds finite, rgb in [0, 1], spread over the scene")
print("policy formats: ok")
