#!/usr/bin/env bash
# The real LeRobot on a dataset with every frame as video (pipelines/lerobot-video.toml): load it
# offline and decode every frame through a DataLoader, train ACT and Diffusion Policy 2 steps
# each on CPU with LeRobot's own entry point, then delete episodes with LeRobot's own editor and
# check the statistics survive; and robomimic's own SequenceDataset over its HDF5 export. Fails
# on any error; nothing is skipped.
#
# LeRobot goes into a venv ($LEROBOT_VENV, default target/lerobot-venv; about 4 GB, 5-10 minutes
# the first time), robomimic 0.3 beside it without its dependencies (its simulator and GPU
# probes do not build here; the dataset reader needs only torch, h5py and numpy).
# Usage: .ci/lerobot.sh [automoma binary] | --install-only
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${LEROBOT_VENV:-target/lerobot-venv}"
bin="${1:-target/debug/automoma}"
install_only=false
[ "${1:-}" = "--install-only" ] && install_only=true && bin=""

if [ ! -x "$venv/bin/lerobot-train" ]; then
  echo "== installing lerobot 0.4.4 into $venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --no-cache-dir --disable-pip-version-check lerobot==0.4.4 av
fi
"$venv/bin/python" -c "import robomimic, h5py" 2>/dev/null \
  || "$venv/bin/pip" install --quiet --no-cache-dir --disable-pip-version-check --no-deps robomimic==0.3.0 h5py termcolor
"$venv/bin/python" -c "import lerobot, av; print('lerobot', lerobot.__version__, 'av', av.__version__)"
if $install_only; then exit 0; fi
[ -x "$bin" ] || cargo build --locked --quiet
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
export HF_HUB_OFFLINE=1 HF_HOME="$work/hf"

echo "== a dataset with stride-1 video"
"$bin" run pipelines/lerobot-video.toml --quiet --cache target/lerobot-cache
ds="$work/lerobot"
cp -r out/lerobot-video/lerobot/summit_franka "$ds"
"$bin" verify "$ds" --format lerobot

echo "== LeRobotDataset offline, every frame through a DataLoader"
"$venv/bin/python" tests/python/lerobot_check.py "$ds"

# ACT's ResNet starts from random weights (ImageNet's would be downloaded); Diffusion's does anyway.
for policy in "act --policy.pretrained_backbone_weights=null" diffusion; do
  echo "== lerobot-train --policy.type=$policy, 2 steps on CPU"
  # shellcheck disable=SC2086
  "$venv/bin/lerobot-train" --dataset.repo_id=automoma/check --dataset.root="$ds" --dataset.video_backend=pyav \
    --policy.type=$policy --policy.device=cpu --policy.push_to_hub=false --steps=2 --batch_size=4 \
    --num_workers=0 --save_checkpoint=false --wandb.enable=false --output_dir="$work/train-${policy%% *}"
done

echo "== lerobot-edit-dataset delete_episodes keeps the statistics"
"$venv/bin/lerobot-edit-dataset" --repo_id=automoma/check --root="$ds" --new_repo_id=automoma/check_del \
  --operation.type=delete_episodes --operation.episode_indices="[0]"
edited="$(dirname "$(find "$ds" -path '*check_del/meta/info.json' | head -1)")/.."
"$venv/bin/python" - "$edited" <<'PY'
import json, sys
stats = json.load(open(f"{sys.argv[1]}/meta/stats.json"))
assert stats and "action" in stats and "observation.state" in stats, f"stats.json after delete_episodes: {list(stats)}"
print("ok: stats.json after delete_episodes has", len(stats), "features")
PY
"$bin" verify "$edited" --format lerobot
echo "== robomimic's SequenceDataset over hdf5/"
"$bin" verify out/lerobot-video --format hdf5
"$venv/bin/python" tests/python/robomimic_check.py out/lerobot-video/hdf5/summit_franka.hdf5
echo "lerobot, robomimic: ok"
