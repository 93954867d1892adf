#!/usr/bin/env bash
# rl-baselines3-zoo with rlnav, run small, in the zoo's own virtual environment (the pinned list
# policies/rl-zoo3/requirements.txt; rl_zoo3's Hugging Face pins clash with LeRobot's). Writes
# results/zoo/output.txt (temporary paths shown as WORK). About 4 minutes on 2 cores with a warm
# package cache:  bash results/zoo/run.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
ZOO="${ZOO:-/tmp/rlnav-zoo}"
WORK="$(mktemp -d)"
python3 -m uv venv -q --allow-existing --python 3.12 "$ZOO"
python3 -m uv pip install -q --python "$ZOO/bin/python" -r policies/rl-zoo3/requirements.txt
python3 -m uv pip install -q --python "$ZOO/bin/python" --no-deps -e .
export OMP_NUM_THREADS=1 HF_HUB_OFFLINE=1
PY="$ZOO/bin/python"
ENV=(--algo ppo --env rlnav/Corridor-v0)
# a small backbone and one env, so that a trial takes seconds (rl-zoo3's sampler picks n_steps)
SMALL=(n_envs:1 "policy_kwargs:dict(features_extractor_class=__import__('rlnav.algos.ppo.model', fromlist=['NavExtractor']).NavExtractor, features_extractor_kwargs=dict(backbone='direct-rgb', features_dim=32))")
OPT=(-optimize --n-trials 2 --n-timesteps 256 --n-evaluations 1 --eval-episodes 1 --n-jobs 1
     --sampler random --pruner none --vec-env dummy --seed 0
     --conf-file policies/rl-zoo3/ppo-backbone.yml --env-kwargs "obs_keys:['rgb']" goal:True)
extractors() {  # the features extractor each trial's best model was trained with
  "$PY" -c "
import sys, glob, rlnav
from stable_baselines3 import PPO
for path in sorted(glob.glob(sys.argv[1] + '/trial_*/best_model.zip')):
    p = PPO.load(path, device='cpu').policy
    print(path.split('/')[-2], type(p.features_extractor).__name__, 'net_arch', p.net_arch)
" "$1"
}
{
  "$PY" -c "import rl_zoo3, torch, stable_baselines3 as s; print('rl_zoo3', rl_zoo3.__version__, 'torch', torch.__version__, 'sb3', s.__version__)"
  echo "## train: ppo-cnn.yml, 1,024 steps"
  "$PY" -m rl_zoo3.train "${ENV[@]}" --gym-packages rlnav --conf-file policies/rl-zoo3/ppo-cnn.yml \
    -n 1024 -f "$WORK/logs" --seed 0 --vec-env dummy 2>&1 | grep -E "total_timesteps|Saving to"
  echo "## record_video as a plain command: rl-zoo3 has no --gym-packages here"
  "$PY" -m rl_zoo3.record_video "${ENV[@]}" -f "$WORK/logs" -n 50 2>&1 | tail -1 || true
  echo "## record_video through python -m rlnav.zoo"
  "$PY" -m rlnav.zoo record_video "${ENV[@]}" -f "$WORK/logs" -n 50 2>&1 | grep "video ready"
  "$PY" -c "
import glob, imageio_ffmpeg
for f in glob.glob('$WORK/logs/ppo/*/videos/*.mp4'):
    frames = imageio_ffmpeg.read_frames(f); meta = next(frames)
    print(f.split('/')[-1], meta['size'], sum(1 for _ in frames), 'frames')
"
  echo "## --optimize, 2 trials, plain rl_zoo3.train: the sampled policy_kwargs replace the file's"
  "$PY" -m rl_zoo3.train "${ENV[@]}" --gym-packages rlnav "${OPT[@]}" -f "$WORK/plain" \
    --optimization-log-path "$WORK/plain/trials" --hyperparams "${SMALL[@]}" 2>&1 \
    | grep -E "Trial . finished|Number of finished trials|Writing report" | cut -c1-160
  extractors "$WORK/plain/trials"
  echo "## --optimize, 2 trials, through python -m rlnav.zoo: the file's extractor is kept"
  "$PY" -m rlnav.zoo train "${ENV[@]}" --gym-packages rlnav "${OPT[@]}" -f "$WORK/kept" \
    --optimization-log-path "$WORK/kept/trials" --hyperparams "${SMALL[@]}" 2>&1 \
    | grep -E "Trial . finished|Number of finished trials|Writing report" | cut -c1-160
  extractors "$WORK/kept/trials"
} 2>&1 | sed "s#$WORK#WORK#g" | tee results/zoo/output.txt
rm -rf "$WORK"
