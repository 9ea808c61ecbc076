#!/usr/bin/env bash
# `make demo`: the whole pipeline that exists, on the shipped default (indoor scenario, default
# sensor layout), small enough to finish in a few minutes on a 2-core machine.
set -euo pipefail
out="${1:-runs/demo}"
tk=".venv/bin/toolkit"
rm -rf "$out"
mkdir -p "$out"

echo "== 1/5 evolve: short NEAT run on the indoor firefighting scenario"
$tk evolve --scenario indoor --generations "${DEMO_GENERATIONS:-4}" --pop "${DEMO_POP:-24}" \
    --episodes 2 --seed 7 --workers "${WORKERS:-2}" --out "$out/evolve"

echo "== 2/5 eval: champion vs the greedy heuristic on held-out layouts"
$tk eval "$out/evolve/champion.pkl" --scenario indoor --trials "${DEMO_TRIALS:-10}" --seed 1000 \
    --workers "${WORKERS:-2}" --json "$out/eval.json" --plot "$out/trajectories.png"

echo "== 3/5 export: champion -> dependency-free C and MicroPython"
$tk inspect "$out/evolve/champion.pkl" --graph "$out/network.svg" > "$out/inspect.txt"
head -n 20 "$out/inspect.txt"
$tk export "$out/evolve/champion.pkl" --target c --out "$out/c"
$tk export "$out/evolve/champion.pkl" --target micropython --out "$out/micropython"

echo "== 4/5 verify: bit-for-bit against neat-python, open and closed loop"
$tk verify "$out/evolve/champion.pkl" --target c --steps 300 --seed 3 --report "$out/verify-c.json"
$tk verify "$out/evolve/champion.pkl" --target micropython --steps 300 --seed 3 --report "$out/verify-mpy.json"

echo "== 5/5 sitl: compiled firmware as its own process over a virtual CAN bus"
$tk sitl "$out/evolve/champion.pkl" --bus can --seed 3 --steps 600 --report "$out/sitl-can.json"
cat "$out/sitl-can.json"
echo
echo "demo outputs in $out"
