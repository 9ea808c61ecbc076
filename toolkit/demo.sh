#!/usr/bin/env bash
# `make demo`: the whole pipeline on the shipped champions, in about two minutes on a 2-core machine
# (after `make install`), ending with one summary table and $out/README.md explaining every output.
#   1. a short NEAT run from scratch (evolution working end to end; not a useful controller);
#   2. the shipped indoor champion against the sensor-only heuristic and the privileged planner on
#      screening maps (held out from training; report maps are kept for reports) at the task's real episode length (300 s);
#   3-6. the indoor champion through inspect/export, bit-exact verification (host C, the MicroPython
#      module under CPython, an emulated Cortex-M4F, the real MicroPython VM) and CAN SITL;
#   7. the shipped rescue and inspection champions at their real time limits (1200 s, 1500 s),
#      exported, verified and driven over MAVLink SITL;
#   8. only with the [rl] extra installed: a short PPO fine-tune, its verify, an eval beside the parent.
# Every command's full output goes to $out/logs/; the screen gets one or two lines per step.
# Knobs (environment): WORKERS, DEMO_MAPS (indoor maps, default 4), DEMO_FIELD_MAPS (default 2),
# DEMO_GENERATIONS, DEMO_POP, DEMO_RL_STEPS, DEMO_RL=0 (skip step 8 even with the extra installed).
set -euo pipefail
out="${1:-runs/demo}"
tk=".venv/bin/toolkit"
py=".venv/bin/python"
workers="${WORKERS:-2}"
maps="${DEMO_MAPS:-4}"
field_maps="${DEMO_FIELD_MAPS:-2}"
rm -rf "$out"
mkdir -p "$out/logs"
demo_start=$(date +%s.%N)
rows=()

now() { date +%s.%N; }
secs() { "$py" -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.1f} s')" "$1" "$(now)"; }
# run LOG CMD...: the command's stdout (and stderr, unless SHOW_STDERR=1: progress bars) into logs/LOG.log;
# on failure, the log's tail and a non-zero exit.
run() {
  local log="$out/logs/$1.log"; shift
  if [ "${SHOW_STDERR:-0}" = 1 ]; then "$@" > "$log" || { tail -n 20 "$log"; echo "FAILED: $*"; exit 1; }
  else "$@" > "$log" 2>&1 || { tail -n 20 "$log"; echo "FAILED: $*"; exit 1; }; fi
}
# json FILE EXPR: a Python expression over the report `r` (strict JSON), printed
json() { "$py" - "$1" "$2" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(eval(sys.argv[2], {"r": r, "pct": lambda x: "-" if x is None else f"{100 * x:.0f}%"}))
PY
}
ok() { [ "$1" = True ] && echo "bit-identical" || echo "MISMATCH"; }
row() { rows+=("$1|$2|$3|$4|$5"); }
title() { echo; echo "== $1"; t0=$(now); }

champ="champions/indoor.pkl"

title "1/8 evolve: a short NEAT run from scratch (indoor, ${DEMO_GENERATIONS:-3} generations of ${DEMO_POP:-16}, 60 s episodes)"
SHOW_STDERR=1 run evolve $tk evolve --scenario indoor --generations "${DEMO_GENERATIONS:-3}" --pop "${DEMO_POP:-16}" \
    --episodes 1 --max-time 60 --seed 7 --workers "$workers" --out "$out/evolve"
best=$("$py" -c 'import sys; from toolkit.bundle import ChampionBundle; print(f"{ChampionBundle.load(sys.argv[1]).fitness:.0f}")' \
    "$out/evolve/champion.pkl")
echo "best fitness $best (seconds of evolution: not a controller; the shipped champion is used next)"
row "1 evolve" "NEAT runs end to end" "champion bundle written" "$(secs "$t0")" "evolve/champion.pkl"
[ -f "$champ" ] || champ="$out/evolve/champion.pkl"

# Screening maps: a demo only looks, and looking at report maps would spend a report block (docs/evolution.md).
title "2/8 eval: $champ vs heuristic and planner, $maps screening maps at 300 s (the task's limit)"
SHOW_STDERR=1 run eval $tk eval "$champ" --scenario indoor --trials "$maps" --maps screening --seed 1 --workers "$workers" \
    --json "$out/eval.json" --plot "$out/trajectories.png"
awk '/^------/ {print prev; on=1} on && /^  [a-z]/ {exit} on {print} {prev=$0}' "$out/logs/eval.log"
res=$(json "$out/eval.json" '" / ".join(k + " " + pct(v["success_rate"]) for k, v in r["rows"].items())')
row "2 eval indoor" "success on $maps screening maps, 300 s" "$res" "$(secs "$t0")" "eval.json, trajectories.png"

title "3/8 inspect + export: pruned IR -> dependency-free C, MicroPython, a Cortex-M4 float32 project"
run inspect $tk inspect "$champ" --graph "$out/network.svg"
sed -n '1,4p' "$out/logs/inspect.log"
run export-c $tk export "$champ" --target c --out "$out/c"
run export-mpy $tk export "$champ" --target micropython --out "$out/micropython"
run export-m4 $tk export "$champ" --target c --numeric float32 --board cortex-m4 --project "$out/project-m4" \
    --out "$out/c-float32"
grep -h '^exactness:' "$out/logs/export-c.log" "$out/logs/export-mpy.log"
grep -c '#define CONTROLLER_IN_' "$out/c/controller.h" | sed 's/^/input name macros in controller.h: /'
row "3 export" "C, MicroPython, M4 project written" "$(grep -c '#define CONTROLLER_IN_' "$out/c/controller.h") named inputs" \
    "$(secs "$t0")" "c/, micropython/, c-float32/, project-m4/"

title "4/8 verify: float64 C (gcc+clang, -O0/-O2) and the MicroPython module under CPython, vs neat-python"
t1=$(now)
run verify-c $tk verify "$champ" --target c --steps 300 --seed 3 --opt-levels=-O0,-O2 --report "$out/verify-c.json"
tail -n 2 "$out/logs/verify-c.log" | head -n 1
row "4a verify C" "float64 C == neat-python, gcc+clang" "$(ok "$(json "$out/verify-c.json" 'r["bit_identical"]')")" \
    "$(secs "$t1")" "verify-c.json"
t1=$(now)
run verify-mpy $tk verify "$champ" --target micropython --vm cpython --steps 300 --seed 3 --report "$out/verify-mpy.json"
tail -n 2 "$out/logs/verify-mpy.log" | head -n 1
row "4b verify .py (CPython)" "float64 libm module under CPython == neat-python" \
    "$(ok "$(json "$out/verify-mpy.json" 'r["bit_identical"]')")" "$(secs "$t1")" "verify-mpy.json"

title "5/8 verify on targets: float32 on an emulated Cortex-M4F (Unicorn), portable float64 in the real MicroPython VM"
t1=$(now)
run verify-m4 $tk verify "$champ" --target c --numeric float32 --board cortex-m4 --steps 200 --episodes 1 --seed 3 \
    --report "$out/verify-f32-m4.json"
tail -n 2 "$out/logs/verify-m4.log" | head -n 1
row "5a verify M4F" "float32 C on Cortex-M4F == float32 reference" \
    "$(ok "$(json "$out/verify-f32-m4.json" 'r["bit_identical"]')")" "$(secs "$t1")" "verify-f32-m4.json"
t1=$(now)
run verify-vm $tk verify "$champ" --target micropython --vm micropython --math portable --steps 200 --episodes 1 \
    --seed 3 --report "$out/verify-mpy-vm.json"
tail -n 2 "$out/logs/verify-vm.log" | head -n 1
row "5b verify MicroPython VM" ".py and .mpy in MicroPython 1.27 == portable reference" \
    "$(ok "$(json "$out/verify-mpy-vm.json" 'r["bit_identical"]')")" "$(secs "$t1")" "verify-mpy-vm.json"

title "6/8 sitl: the compiled firmware as its own process over a virtual CAN bus (600 steps = 60 s of a 300 s task)"
run sitl-can $tk sitl "$champ" --bus can --seed 3 --steps 600 --report "$out/sitl-can.json"
json "$out/sitl-can.json" '"bit_identical={} steps={} frames sent={} dropped={} (a partial episode: success is not judged)".format(r.get("bit_identical"), r.get("steps"), r.get("frames_sent"), r.get("frames_dropped"))'
row "6 sitl CAN" "firmware over vCAN == in-process reference" "$(ok "$(json "$out/sitl-can.json" 'r.get("bit_identical")')")" \
    "$(secs "$t0")" "sitl-can.json"

title "7/8 the field scenarios: shipped rescue and inspection champions"
for sc in rescue inspection; do
  c="champions/$sc.pkl"
  [ -f "$c" ] || { echo "no $c shipped; skipping"; continue; }
  t1=$(now)
  # The sensor-only heuristic and the planner take about a minute per map at these lengths, so this
  # reruns the champion alone and prints the shipped 50-map (rescue) / 30-map (inspection) table beside it.
  SHOW_STDERR=1 run "eval-$sc" $tk eval "$c" --scenario "$sc" --trials "$field_maps" --maps screening --seed 1 \
      --baselines none --workers "$workers" --json "$out/eval-$sc.json"
  json "$out/eval-$sc.json" '"{}: champion {} on {} maps at {:g} s here".format(r["scenario"], pct(r["rows"]["champion"]["success_rate"]), r["trials"], r["max_time_s"])'
  json "champions/$sc-eval.json" '"  shipped eval (champions/'"$sc"'-eval.json, {} maps at {:g} s): ".format(r["trials"], r["max_time_s"]) + ", ".join(k + " " + pct(v["success_rate"]) for k, v in r["rows"].items())'
  limit=$(json "$out/eval-$sc.json" '"{:g}".format(r["max_time_s"])')  # eval's default: the task's limit
  row "7 eval $sc" "champion, $field_maps maps at $limit s" \
      "$(json "$out/eval-$sc.json" 'pct(r["rows"]["champion"]["success_rate"])')" "$(secs "$t1")" "eval-$sc.json"
  t1=$(now)
  run "export-$sc" $tk export "$c" --target c --out "$out/c-$sc"
  run "verify-$sc" $tk verify "$c" --target c --steps 200 --seed 3 --compilers gcc --opt-levels=-O2 \
      --report "$out/verify-c-$sc.json"
  run "sitl-$sc" $tk sitl "$c" --bus mavlink --seed 3 --steps 200 --report "$out/sitl-mavlink-$sc.json"
  v=$(ok "$(json "$out/verify-c-$sc.json" 'r["bit_identical"]')")
  s=$(ok "$(json "$out/sitl-mavlink-$sc.json" 'r.get("bit_identical")')")
  echo "$sc: C export $v vs neat-python; MAVLink SITL $s ($(json "$out/sitl-mavlink-$sc.json" 'r.get("steps")') steps)"
  row "7 $sc C + SITL" "C == neat-python; firmware over MAVLink" "C $v, SITL $s" "$(secs "$t1")" \
      "c-$sc/, verify-c-$sc.json, sitl-mavlink-$sc.json"
done

title "8/8 RL: PPO fine-tune of the indoor champion (needs the [rl] extra)"
if [ "${DEMO_RL:-1}" != 0 ] && "$py" -c "import torch, stable_baselines3" 2>/dev/null; then
  run finetune $tk finetune "$champ" --steps "${DEMO_RL_STEPS:-4096}" --seed 1 --validation-episodes 1 --no-progress \
      --out "$out/finetune"
  tail -n 2 "$out/logs/finetune.log"
  run verify-finetune $tk verify "$out/finetune/champion.pkl" --target c --steps 200 --seed 3 --compilers gcc \
      --opt-levels=-O2 --report "$out/verify-finetune.json"
  row "8 RL" "PPO fine-tune, its C == neat-python" "$(ok "$(json "$out/verify-finetune.json" 'r["bit_identical"]')")" \
      "$(secs "$t0")" "finetune/, verify-finetune.json"
elif [ "${DEMO_RL:-1}" = 0 ]; then
  echo "skipped (DEMO_RL=0)"
  row "8 RL" "PPO fine-tune" "skipped (DEMO_RL=0)" "-" "-"
else
  echo "skipped: the [rl] extra (torch, stable-baselines3, ~200 MB) is not installed; \`make demo RL=1\` installs it"
  row "8 RL" "PPO fine-tune" "skipped (no [rl] extra; make demo RL=1)" "-" "-"
fi

cat > "$out/README.md" <<EOF
# What \`make demo\` wrote here

Every command's full output is in \`logs/<step>.log\`; the champion used is \`$champ\`.

| path | what it is |
| --- | --- |
| \`evolve/\` | step 1: a ${DEMO_GENERATIONS:-3}-generation NEAT run from scratch (\`champion.pkl\` bundle, \`run.json\`, checkpoints): evolution working, not a useful controller |
| \`eval.json\` | step 2: the indoor champion, the sensor-only heuristic and the privileged planner on $maps screening maps at 300 s; every episode's record |
| \`trajectories.png\` | step 2: each controller's path on the first of those maps (title: your \`--seed\` and the map's derived seed) |
| \`network.svg\` | step 3: the pruned network (\`toolkit inspect --graph\`) |
| \`c/\` | step 3: \`controller.h\`/\`controller.c\`, float64 (libm), plus \`controller.manifest.json\`; the header lists every input's name, unit and range and defines \`CONTROLLER_IN_<NAME>\` (docs/manifest.md) |
| \`micropython/\` | step 3: \`controller.py\`, float64 with portable math (the default for MicroPython: bit-exact in the real VM) |
| \`c-float32/\` | step 3: the float32 C export (portable math) for the Cortex-M4F |
| \`project-m4/\` | step 3: a ready-to-build Cortex-M4 firmware project (Makefile, main.c, HAL stub, platformio.ini, Arduino sketch) |
| \`verify-c.json\` | step 4: float64 C built with gcc and clang at -O0 and -O2, bit for bit against neat-python (random vectors and closed-loop traces) |
| \`verify-mpy.json\` | step 4: the float64 libm module imported into CPython, against neat-python (this is CPython, not the VM) |
| \`verify-f32-m4.json\` | step 5: float32 C cross-compiled for the Cortex-M4F and run in Unicorn, against the numpy float32 reference; instruction and stack counts |
| \`verify-mpy-vm.json\` | step 5: the portable float64 module as \`.py\` and \`.mpy\` in the real MicroPython 1.27 VM (WebAssembly under Node) |
| \`sitl-can.json\` | step 6: the firmware as its own process over a virtual CAN bus, 600 control steps (60 s of the 300 s task, so \`success\` is not a verdict) |
| \`eval-rescue.json\`, \`eval-inspection.json\` | step 7: the field champions alone on $field_maps screening maps at their real time limits (1200 s, 1500 s); the baselines' rows are in the shipped \`champions/*-eval.json\` |
| \`c-rescue/\`, \`c-inspection/\` | step 7: their C exports (with proximity LIDAR encodings and ranges in the header) |
| \`verify-c-rescue.json\`, \`verify-c-inspection.json\` | step 7: their C (gcc -O2) against neat-python |
| \`sitl-mavlink-rescue.json\`, \`sitl-mavlink-inspection.json\` | step 7: the firmware over MAVLink (UDP), 200 steps each |
| \`finetune/\`, \`verify-finetune.json\` | step 8, only with the [rl] extra: the PPO fine-tuned bundle and its verification |
| \`logs/\` | the full output of every command |
EOF

echo
echo "== summary ($(secs "$demo_start") in all; outputs in $out, explained in $out/README.md)"
{
  echo "step|checked|result|time|output"
  printf '%s\n' "${rows[@]}"
} | "$py" -c '
import sys
rows = [line.rstrip("\n").split("|") for line in sys.stdin if line.strip()]
w = [max(len(r[i]) for r in rows) for i in range(5)]
for k, r in enumerate(rows):
    print("  ".join(c.ljust(w[i]) for i, c in enumerate(r)).rstrip())
    if k == 0:
        print("  ".join("-" * x for x in w))
'
