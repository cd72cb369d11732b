#!/usr/bin/env bash
# The GPU check, for a machine with a CUDA GPU (no test needs one): each of the four training scripts
# for a few thousand steps on CUDA, the test protocol on its model, and a resume to 4000 steps.
#   bash benchmarks/gpu_check.sh [out-folder]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-/tmp/gpu_check}
mkdir -p "$out" && cd "$out"
python -c "import torch; assert torch.cuda.is_available(), 'no CUDA GPU here'; print('GPU:', torch.cuda.get_device_name(0))"
check_resumed() {  # a run's checkpoint reached $2 steps and holds the CUDA generator state
  python - "$1" "$2" <<'PY'
import sys, torch
checkpoint = torch.load(f"{sys.argv[1]}/checkpoint.pt", map_location="cpu", weights_only=False)
assert checkpoint["global_step"] == int(sys.argv[2]), checkpoint["global_step"]
assert checkpoint["rng"]["cuda"], "the CUDA generator state was not checkpointed"
print("resumed to", checkpoint["global_step"], "steps")
PY
}
short=(--total-timesteps 3000 --learning-starts 1000 --eval-episodes 3 --eval-every 1500 --eval-every-episodes 2 --cuda)
for script in td3_sac.py td3_sac_gail_fixed.py td3_sac_gail_adaptive.py; do
  name=${script%.py}
  echo "== $script on CUDA"
  python "$root/$script" --env-id Hopper-v5 --exp-name "gpu_$name" "${short[@]}" $([ "$script" = td3_sac_gail_adaptive.py ] && echo --adapt-window 500)
  run=$(ls -d runs/Hopper-v5__gpu_${name}__1__* | tail -n 1)
  python "$root/evaluate.py" --checkpoint "$run/model.pt" --experts "$root/experts/Hopper-v5.json" --episodes 3 --out "$out/reeval_$name"
  python "$root/$script" --resume "$run" --total-timesteps 4000
  check_resumed "$run" 4000
done
echo "== ppo_gail.py on CUDA"
python "$root/ppo_gail.py" --env-id Hopper-v5 --exp-name gpu_ppo --total-timesteps 2048 --num-steps 512 --num-envs 2 --eval-every 1024 --eval-every-episodes 2 --eval-episodes 3 --cuda
run=$(ls -d runs/Hopper-v5__gpu_ppo__1__* | tail -n 1)
python "$root/evaluate.py" --checkpoint "$run/model.pt" --experts "$root/experts/Hopper-v5.json" --episodes 3 --out "$out/reeval_ppo"
python "$root/ppo_gail.py" --resume "$run" --total-timesteps 3072
check_resumed "$run" 3072
echo "== generate_experts.py on CUDA"
python "$root/generate_experts.py" --env-id Hopper-v5 --num-seeds 1 --total-timesteps 3000 --learning-starts 1000 --rollout-episodes 2 --num-expert-episodes 2 --output-dir "$out/experts" --cuda
echo "GPU check passed"
