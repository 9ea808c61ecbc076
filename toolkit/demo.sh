#!/usr/bin/env bash
# `make demo`: the whole pipeline that exists, on the shipped default (the indoor firefighting
# scenario, default sensor layout, the shipped champion champions/indoor.pkl), small enough to
# finish in a few minutes on a 2-core machine.
#   1. a short NEAT run from scratch, to show evolution working end to end;
#   2-6. the shipped indoor champion (evolved by a longer run, command in champions/indoor.md) through
#        eval, inspect/export, verify on host/Cortex-M4/MicroPython VM, and CAN SITL.
#   7. the shipped outdoor rescue and industrial inspection champions: a short held-out eval each,
#      then export + bit-exact verify of their C;
#   8. with the [rl] extra installed: a short PPO fine-tune of the indoor champion (topology fixed),
#      its bit-exact verify, and an eval with NEAT and NEAT + PPO side by side.
# Without a shipped champion, steps 2-6 and 8 use the champion of step 1.
set -euo pipefail
out="${1:-runs/demo}"
tk=".venv/bin/toolkit"
workers="${WORKERS:-2}"
rm -rf "$out"
mkdir -p "$out"

echo "== 1/8 evolve: short NEAT run on the indoor firefighting scenario"
$tk evolve --scenario indoor --generations "${DEMO_GENERATIONS:-4}" --pop "${DEMO_POP:-24}" \
    --episodes 2 --seed 7 --workers "$workers" --out "$out/evolve"

champ="champions/indoor.pkl"
[ -f "$champ" ] || champ="$out/evolve/champion.pkl"
echo "champion for the rest of the demo: $champ"

echo "== 2/8 eval: champion vs the sensor-only heuristic and the privileged planner on held-out layouts"
$tk eval "$champ" --scenario indoor --trials "${DEMO_TRIALS:-20}" --seed 1000 \
    --workers "$workers" --json "$out/eval.json" --plot "$out/trajectories.png"

echo "== 3/8 inspect + export: champion -> pruned IR -> dependency-free C and MicroPython"
$tk inspect "$champ" --graph "$out/network.svg" > "$out/inspect.txt"
sed -n '1,6p' "$out/inspect.txt"
$tk export "$champ" --target c --out "$out/c"
$tk export "$champ" --target micropython --out "$out/micropython"
$tk export "$champ" --target c --numeric float32 --board cortex-m4 --project "$out/project-m4" \
    --out "$out/c-float32" --report

echo "== 4/8 verify: float64 C (gcc+clang, -O0..-O3) and MicroPython bit-for-bit against neat-python"
$tk verify "$champ" --target c --steps 300 --seed 3 --report "$out/verify-c.json"
$tk verify "$champ" --target micropython --steps 300 --seed 3 --report "$out/verify-mpy.json"

echo "== 5/8 verify on targets: float32 on an emulated Cortex-M4F, portable math in the real MicroPython VM"
$tk verify "$champ" --target c --numeric float32 --board host,cortex-m4 --steps 300 --episodes 2 --seed 3 \
    --report "$out/verify-f32-m4.json"
$tk verify "$champ" --target micropython --vm micropython --math portable --steps 200 --episodes 1 --seed 3 \
    --report "$out/verify-mpy-vm.json"

echo "== 6/8 sitl: compiled firmware as its own process over a virtual CAN bus"
$tk sitl "$champ" --bus can --seed 3 --steps 600 --report "$out/sitl-can.json" > "$out/sitl-can.out"
.venv/bin/python - "$out/sitl-can.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
keys = ["bit_identical", "steps", "frames_sent", "frames_dropped", "failsafe_events", "fitness", "success"]
print(json.dumps({k: r.get(k) for k in keys}, indent=1))
PY

echo "== 7/8 the other scenarios: shipped rescue and inspection champions (short eval, export, verify, SITL over MAVLink)"
for sc in rescue inspection; do
  c="champions/$sc.pkl"
  [ -f "$c" ] || { echo "no $c shipped; skipping"; continue; }
  $tk eval "$c" --scenario "$sc" --trials "${DEMO_FIELD_TRIALS:-2}" --seed 1000 --max-time "${DEMO_FIELD_TIME:-200}" \
      --workers "$workers" --json "$out/eval-$sc.json"
  $tk export "$c" --target c --out "$out/c-$sc"
  $tk verify "$c" --target c --steps 200 --seed 3 --report "$out/verify-c-$sc.json" | tail -n 1
  $tk sitl "$c" --bus mavlink --seed 3 --steps 200 --report "$out/sitl-mavlink-$sc.json" > "$out/sitl-mavlink-$sc.out"
  .venv/bin/python - "$out/sitl-mavlink-$sc.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"sitl mavlink {r['scenario']}: bit_identical={r['bit_identical']} steps={r['steps']} "
      f"tilt on the wire={r['layout'].get('tilt', False)}")
PY
done

echo "== 8/8 RL: PPO fine-tune of the indoor champion's weights, verify, eval beside the parent"
if .venv/bin/python -c "import torch, stable_baselines3" 2>/dev/null; then
  $tk finetune "$champ" --steps "${DEMO_RL_STEPS:-4096}" --seed 1 --validation-episodes 1 --no-progress \
      --out "$out/finetune" | tail -n 4
  $tk verify "$out/finetune/champion.pkl" --target c --steps 200 --seed 3 --report "$out/verify-finetune.json" \
      | tail -n 1
  $tk eval "$champ" --scenario indoor --trials "${DEMO_RL_TRIALS:-6}" --seed 1000 --baselines heuristic \
      --finetuned "$out/finetune/champion.pkl" --workers "$workers" --json "$out/eval-finetune.json"
else
  echo "the [rl] extra is not installed (make install RL=0?); skipping"
fi
echo
echo "demo outputs in $out"
