#!/usr/bin/env bash
# The GPU check, for a machine with a CUDA GPU (no test needs one): each of the four training scripts
# for a few thousand steps on CUDA, the test protocol on its model, and a resume to 4000 steps; then
# LunarLander, the paper's controller, two identical runs compared, and a CPU run resumed on the GPU.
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
echo "== LunarLander, and the paper's controller, on CUDA"
python "$root/td3_sac_gail_adaptive.py" --env-id LunarLanderContinuous-v3 --exp-name gpu_ll "${short[@]}" --adapt-window 500
python "$root/td3_sac_gail_adaptive.py" --env-id Hopper-v5 --exp-name gpu_paper "${short[@]}" --adapt-window 500 --controller paper
echo "== two identical CUDA runs: the same episodes and weights"
for copy in a b; do
  python "$root/td3_sac_gail_fixed.py" --env-id Hopper-v5 --exp-name "gpu_same_$copy" "${short[@]}"
done
python - runs/Hopper-v5__gpu_same_a__1__* runs/Hopper-v5__gpu_same_b__1__* <<'PY'
import sys, torch
a, b = sys.argv[1], sys.argv[2]
assert open(f"{a}/episodes.csv").read() == open(f"{b}/episodes.csv").read(), "the episodes differ"
wa, wb = (torch.load(f"{run}/model.pt", map_location="cpu", weights_only=False)["actor"] for run in (a, b))
assert all(torch.equal(wa[key], wb[key]) for key in wa), "the actors differ"
print("identical: episodes and actor weights")
PY
echo "== a CPU run resumed on CUDA"
python "$root/td3_sac_gail_fixed.py" --env-id Hopper-v5 --exp-name gpu_from_cpu "${short[@]::${#short[@]}-1}" --no-cuda --total-timesteps 2000
run=$(ls -d runs/Hopper-v5__gpu_from_cpu__1__* | tail -n 1)
python "$root/td3_sac_gail_fixed.py" --resume "$run" --total-timesteps 3000 --cuda 2>&1 | tee "$out/from_cpu.log"
grep -q "saved with 0 GPU(s) and this run has" "$out/from_cpu.log"
check_resumed "$run" 3000
echo "== generate_experts.py on CUDA"
python "$root/generate_experts.py" --env-id Hopper-v5 --num-seeds 1 --total-timesteps 3000 --learning-starts 1000 --rollout-episodes 2 --num-expert-episodes 2 --output-dir "$out/experts" --cuda
echo "GPU check passed"
