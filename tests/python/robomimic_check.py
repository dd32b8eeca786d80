"""robomimic's own `SequenceDataset` (robomimic 0.3) iterates an automoma robomimic HDF5 export:
every sequence of every demo, with next observations, actions, rewards and dones. Exits
non-zero on failure.

Usage: python robomimic_check.py FILE.hdf5
"""

import sys

import robomimic.utils.obs_utils as ObsUtils
from robomimic.utils.dataset import SequenceDataset

path = sys.argv[1]
keys = ["robot_joints", "gripper", "object_joints", "handle_pose", "ee_pose"]
ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": keys, "rgb": []}})
ds = SequenceDataset(
    hdf5_path=path,
    obs_keys=keys,
    dataset_keys=("actions", "rewards", "dones"),
    load_next_obs=True,
    frame_stack=1,
    seq_length=10,
    pad_frame_stack=True,
    pad_seq_length=True,
    get_pad_mask=False,
    goal_mode=None,
    hdf5_cache_mode="all",
    hdf5_use_swmr=True,
    hdf5_normalize_obs=False,
    filter_by_attribute=None,
)
n = 0
for i in range(len(ds)):
    item = ds[i]
    assert item["actions"].shape[0] == 10 and item["obs"]["robot_joints"].ndim == 2, item["actions"].shape
    n += 1
print(f"ok: robomimic SequenceDataset read {n} sequences of {ds.n_demos} demos from {path}")
