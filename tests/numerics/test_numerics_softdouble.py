"""Correctly rounded double arithmetic on the soft-double Cortex-M targets (issue 25), for real.

libgcc's Thumb-2 ``__aeabi_dsub`` (the M4F's double subtraction: its FPU is single precision)
rounds on the sticky bit instead of the round bit when the exponents differ by 33 and the result
shifts left by one bit. ``firmware_templates/numerics/rover_softdouble.c`` replaces it. Everything
here runs the real cross compiler and Unicorn (or the host's hardware), no mocks:
- the override against the host's IEEE hardware, natively (gcc and clang, -O0 and -O2);
- the gap-32..34 regression vectors (the issue's pair first) on the emulated M4 and M0, with the
  override (0 wrong) and with libgcc's routine (wrong on the M4, right on the M0);
- the arithmetic self-test of every soft-float entry point the generated code uses, and its cache;
- a property test per activation through its cancellation bands, host reference vs M4 and M0;
- ``verify_mode --board cortex-m4`` failing on libgcc's routine and passing with the fix;
- a wide (730-input, recurrent) genome verifying on the M4 through a chunked input stream;
- ``toolkit verify --board cortex-m4`` on a 730-input neat-python genome: exit 0, and exit 1 with
  ``ROVER_LIBGCC_DOUBLE=1``.
"""

from __future__ import annotations

import pickle
import random
import struct
import subprocess
from pathlib import Path

import pytest

from codegen.numerics import bands
from codegen.numerics import softfloat_selftest as st
from codegen.numerics import verify_batch as vb
from codegen.numerics import verify_modes as vm_
from codegen.numerics.render_modes import _FLOAT_ACTS, ModeSpec, render_c
from codegen.numerics.sample_programs import random_program, single_node_program
from codegen.targets import cortex_m, host

pytestmark = pytest.mark.skipif(not cortex_m.toolchain_available("cortex-m4"),
                                reason="arm-none-eabi-gcc / unicorn / pyelftools missing")
SPEC = ModeSpec("float64", "portable")
ACTS = sorted(_FLOAT_ACTS)
BOARDS = ("cortex-m4", "cortex-m0")
REPO = Path(__file__).resolve().parents[2]


def _bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


@pytest.fixture(autouse=True)
def _own_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Self-test results go to a fresh directory, not the shared build/ cache; libgcc override on."""
    monkeypatch.setenv("ROVER_SELFTEST_CACHE", str(tmp_path_factory.mktemp("selftest-cache")))
    monkeypatch.delenv("ROVER_LIBGCC_DOUBLE", raising=False)


# ---------------------------------------------------------------------------------------------
# the override against the host's hardware

_DRIVER = r"""
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
uint64_t rover_dadd_bits(uint64_t a, uint64_t b);
uint64_t rover_dsub_bits(uint64_t a, uint64_t b);
uint64_t rover_i2d_bits(int32_t v);
uint64_t rover_ui2d_bits(uint32_t v);
uint64_t rover_l2d_bits(int64_t v);
uint64_t rover_ul2d_bits(uint64_t v);
uint64_t rover_f2d_bits(uint32_t f);
static uint64_t s = 88172645463325252ull;
static uint64_t rnd(void) { s ^= s << 13; s ^= s >> 7; s ^= s << 17; return s; }
static uint64_t D(double x) { uint64_t b; memcpy(&b, &x, 8); return b; }
static double F(uint64_t b) { double x; memcpy(&x, &b, 8); return x; }
static int nan_(uint64_t b) { return (b & ~(1ull << 63)) > 0x7ff0000000000000ull; }
static uint64_t pick(void) {
    uint64_t r = rnd(), b = rnd();
    switch (r & 7u) {
    case 0: return b;
    case 1: return b & 0x800fffffffffffffull;
    case 2: return (b & 0x8000000000000000ull) | 0x7ff0000000000000ull | (((r >> 9) & 1u) ? (b & 0xfffffffffffffull) : 0u);
    case 3: return (b & 0x800fffffffffffffull) | ((uint64_t)(2045u + (r >> 8) % 2u) << 52);
    default: return (b & 0x800fffffffffffffull) | ((uint64_t)(1023u - 40u + (r >> 8) % 80u) << 52);
    }
}
/* equal; or an invalid operation's NaN (the documented sign: x86 gives fff8..., we give 7ff8...); or,
 * with two NaN operands, either one quieted (x86 returns its first source operand, and which one
 * that is for a commutative + depends on the compiler: gcc -O0 swaps them) */
static int ok(uint64_t h, uint64_t t, uint64_t a, uint64_t b) {
    const uint64_t q = 0x0008000000000000ull;
    if (h == t) return 1;
    if (!nan_(h) || !nan_(t)) return 0;
    if (!nan_(a) && !nan_(b)) return t == 0x7ff8000000000000ull;
    return nan_(a) && nan_(b) && (t == (a | q) || t == (b | q) || t == ((b ^ (1ull << 63)) | q));
}
int main(int argc, char **argv) {
    long n = argc > 1 ? atol(argv[1]) : 100000, i, bad = 0;
    for (i = 0; i < n; i++) {
        uint64_t a = pick(), b, r = rnd();
        if (r & 1u) { /* b with exponent a's - (0..69): every alignment, the gap-33 one included */
            int ea = (int)((a >> 52) & 0x7ffu), eb = ea - (int)((r >> 1) % 70u);
            b = (rnd() & 0x800fffffffffffffull) | ((uint64_t)(eb < 0 ? 0 : eb) << 52);
            if ((r >> 10) & 1u) { uint64_t t = a; a = b; b = t; }
        } else {
            b = pick();
        }
        bad += !ok(D(F(a) + F(b)), rover_dadd_bits(a, b), a, b);
        bad += !ok(D(F(a) - F(b)), rover_dsub_bits(a, b), a, b);
        {
            int32_t iv = (int32_t)rnd();
            uint64_t lv = rnd() >> (rnd() % 64u);
            int64_t sl = (int64_t)rnd() / (int64_t)(1u + rnd() % 1000u);
            uint32_t fv = (uint32_t)rnd();
            float ff;
            memcpy(&ff, &fv, 4);
            bad += D((double)iv) != rover_i2d_bits(iv);
            bad += D((double)(uint32_t)iv) != rover_ui2d_bits((uint32_t)iv);
            bad += D((double)lv) != rover_ul2d_bits(lv);
            bad += D((double)sl) != rover_l2d_bits(sl);
            bad += D((double)ff) != rover_f2d_bits(fv);
        }
    }
    printf("%ld %016llx\n", bad, (unsigned long long)rover_dsub_bits(D(0x1.3b2d5d8ef8128p-33), D(1.0)));
    return 0;
}
"""


@pytest.mark.parametrize("cc", host.available_compilers())
@pytest.mark.parametrize("opt", ["-O0", "-O2", "-O2 portable-clz"])
def test_softdouble_matches_host_hardware(cc: str, opt: str, tmp_path: Path) -> None:
    files = {"rover_softdouble.c": cortex_m.SOFTDOUBLE_SOURCE.read_text(), "driver.c": _DRIVER}
    extra = ["-DROVER_SOFTDOUBLE_PORTABLE_CLZ"] if "portable-clz" in opt else []  # the plain C99 leading-zero count
    exe = host.build(files, ["rover_softdouble.c", "driver.c"], tmp_path, cc=cc, opt=opt.split()[0],
                     extra_flags=extra)
    bad, pair = subprocess.run([str(exe), "200000"], capture_output=True, text=True, check=True).stdout.split()
    assert int(bad) == 0
    assert int(pair, 16) == st.ISSUE25_RESULT


# ---------------------------------------------------------------------------------------------
# gap-33 regression vectors on the emulated targets

@pytest.fixture(scope="module")
def gap_records() -> tuple[list[tuple[int, int, int]], list[int]]:
    idx = {n: i for i, n in enumerate(st.OPS)}
    a, b = (_bits(x) for x in st.ISSUE25_PAIR)
    recs = [(idx["dsub"], a, b), (idx["dadd"], a, b ^ st.SIGN), (idx["drsub"], b, a)]
    rng = random.Random(33)
    for gap in (32, 33, 34):
        recs += [(idx[rng.choice(("dsub", "dadd", "drsub"))], x, y) for x, y in st.gap_pairs(rng, 700, (gap,))]
    return recs, st.host_results(recs)


@pytest.mark.parametrize("board", BOARDS)
def test_gap33_vectors_pass_with_the_override(board: str, gap_records) -> None:  # noqa: ANN001
    recs, want = gap_records
    got = st.target_results(board, recs, softdouble=True)
    assert got[0] == st.ISSUE25_RESULT and want[0] == st.ISSUE25_RESULT
    res = st.compare(recs, want, got)
    assert res["wrong"] == 0, st.summary(res)


def test_gap33_vectors_show_libgcc_misrounding_on_m4_only(gap_records) -> None:  # noqa: ANN001
    recs, want = gap_records
    m4 = st.compare(recs, want, st.target_results("cortex-m4", recs, softdouble=False))
    assert m4["per_op"]["dsub"]["first"][0]["target"] == f"{st.ISSUE25_RESULT + 1:016x}"  # the issue's ...2b
    assert m4["wrong"] > 50, st.summary(m4)
    assert {k for k, v in m4["per_op"].items() if v["wrong"]} == {"dsub", "dadd", "drsub"}
    m0 = st.compare(recs, want, st.target_results("cortex-m0", recs, softdouble=False))
    assert m0["wrong"] == 0, st.summary(m0)  # libgcc's generic C soft-float (armv6-m) rounds right


# ---------------------------------------------------------------------------------------------
# the self-test of every entry point, and its cache

@pytest.mark.parametrize("board", BOARDS)
def test_selftest_every_routine_is_right_with_the_override(board: str) -> None:
    res = st.run_selftest(board, 6000, seed=7)
    assert res["wrong"] == 0, st.summary(res)
    assert all(v["count"] > 0 for v in res["per_op"].values()), {k: v["count"] for k, v in res["per_op"].items()}


def test_selftest_is_cached_per_toolchain_and_sources(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROVER_SELFTEST_CACHE", str(tmp_path))
    first = st.cached_selftest("cortex-m4", 1500, softdouble=False)
    assert first["cached"] is None and first["wrong"] > 0 and first["toolchain"].startswith("arm-none-eabi-gcc")
    again = st.cached_selftest("cortex-m4", 1500, softdouble=False)
    assert again["cached"] == str(tmp_path / f"cortex-m4-{first['key']}.json")
    assert again["per_op"] == first["per_op"]
    fixed = st.cached_selftest("cortex-m4", 1500, softdouble=True)  # another key: other sources
    assert fixed["key"] != first["key"] and fixed["cached"] is None and fixed["wrong"] == 0


# ---------------------------------------------------------------------------------------------
# property test per activation: its argument through the cancellation bands

@pytest.fixture(scope="module")
def band_runs() -> dict[tuple[str, bool], tuple[list, list]]:
    programs = [single_node_program(a) for a in ACTS]
    out = {}
    for board, per_band in (("cortex-m4", 6), ("cortex-m0", 2)):
        jobs = [(i, [[z] for z in bands.activation_args(a, per_band)]) for i, a in enumerate(ACTS)]
        ref = [vm_.reference_outputs(programs[i], SPEC, [t])[0] for i, t in jobs]
        for sd in (True, False) if board == "cortex-m4" else (True,):
            got = vb.cortex_m_outputs_batch(programs, SPEC, jobs, board, softdouble=sd)
            out[(board, sd)] = (ref, got)
    return out


@pytest.mark.parametrize("board", BOARDS)
@pytest.mark.parametrize("activation", ACTS)
def test_activation_bands_bit_exact_on_target(band_runs, board: str, activation: str) -> None:  # noqa: ANN001
    ref, got = band_runs[(board, True)]
    i = ACTS.index(activation)
    assert len(ref[i]) >= 14
    assert vm_.first_mismatch([ref[i]], [got[i]], SPEC) is None


def test_activation_bands_catch_libgcc_on_m4(band_runs) -> None:  # noqa: ANN001
    ref, got = band_runs[("cortex-m4", False)]
    wrong = {a for i, a in enumerate(ACTS) if vm_.first_mismatch([ref[i]], [got[i]], SPEC)}
    assert {"elu", "selu"} <= wrong, wrong  # exp(z) - 1 at a gap of 33


# ---------------------------------------------------------------------------------------------
# verify_mode --board cortex-m4: fails on the old behaviour, passes with the fix

def test_verify_board_m4_fails_with_libgcc_passes_with_override() -> None:
    prog = single_node_program("elu")
    rng = random.Random(5)
    traces = [[[rng.gauss(0.0, 3.0)] for _ in range(60)]]  # ordinary inputs: they never reach the band
    kw = {"compilers": ("gcc",), "boards": ("cortex-m4",), "micropython_vm": False, "selftest_count": 3000}
    old = vm_.verify_mode(prog, SPEC, traces, softdouble=False, **kw)
    assert not old.bit_identical
    assert "cortex-m4" in old.mismatches and "cortex-m4-arithmetic-selftest" in old.mismatches
    assert "host-gcc" not in old.mismatches and old.band_vectors > 0
    new = vm_.verify_mode(prog, SPEC, traces, **kw)
    assert new.bit_identical, new.mismatches
    assert new.selftests["cortex-m4"]["wrong"] == 0 and new.selftests["cortex-m4"]["softdouble"] is True
    assert new.comparisons["cortex-m4"] == 60 + new.band_vectors


# ---------------------------------------------------------------------------------------------
# wide genomes: the input stream in chunks that fit the board's real RAM

def test_730_input_genome_verifies_on_m4_in_chunks() -> None:
    part, _base, _flash, ram = cortex_m.BOARD_PARTS["cortex-m4"]
    assert (part, ram) == ("STM32F401RE", 96 << 10)
    cap = cortex_m.harness_capacity("cortex-m4", 730, 2, 8, 0)
    assert cap < 100 and cap * (1 + (730 + 2) * 8) <= ram  # a 100-step trace does not fit at once: chunks
    prog = random_program(25, ["elu", "sigmoid", "tanh", "selu", "softplus", "gauss"], ["sum"], num_inputs=730,
                          num_hidden=3, num_outputs=2, recurrent=True, fan_in=730, weight_scale=0.2)
    rng = random.Random(730)
    traces = [[[rng.gauss(0.0, 1.0) for _ in range(730)] for _ in range(100)]]  # one trace: state carries over
    rep = vm_.verify_mode(prog, SPEC, traces, compilers=("gcc",), boards=("cortex-m4",), micropython_vm=False,
                          selftest_count=1000)
    assert rep.bit_identical, rep.mismatches
    assert rep.comparisons["cortex-m4"] == (100 + rep.band_vectors) * 2
    b, res = cortex_m.build_and_run(render_c(prog, SPEC), "cortex-m4", [traces[0][:40]], 730, 2, ctype="double",
                                    count=False)
    assert b.symbols["harness_reset"][1] == cap and len(res[0].outputs) == 40


def test_genome_too_wide_for_the_part_still_runs_in_the_emulator_map() -> None:
    prog = random_program(3, ["elu", "tanh"], ["sum"], num_inputs=1200, num_hidden=1, num_outputs=2, fan_in=40)
    rng = random.Random(12)
    traces = [[[rng.gauss(0.0, 1.0) for _ in range(1200)] for _ in range(3)]]
    b, res = cortex_m.build_and_run(render_c(prog, SPEC), "cortex-m0", traces, 1200, 2, ctype="double", count=False)
    assert "does not fit cortex-m0's RAM (STM32F030R8: 8 KiB" in b.ram_note
    ref = vm_.reference_outputs(prog, SPEC, traces)
    assert vm_.first_mismatch(ref, [r.outputs for r in res], SPEC) is None


# ---------------------------------------------------------------------------------------------
# toolkit verify --board cortex-m4 through the CLI

def _wide_elu_genome(tmp_path: Path) -> list[str]:
    """A neat-python genome with 730 inputs, 2 elu outputs, 10% of the direct connections (146)."""
    import re

    import neat

    src = (REPO / "tests" / "data" / "reference-genomes" / "bipedal-walker" / "config-feedforward").read_text()
    cfg = (src.replace("num_inputs              = 24", "num_inputs              = 730")
           .replace("num_outputs             = 4", "num_outputs             = 2")
           .replace("activation_options      = tanh relu sigmoid", "activation_options      = tanh relu sigmoid elu"))
    cfg = re.sub(r"initial_connection\s*=.*", "initial_connection      = partial_direct 0.1", cfg)
    (tmp_path / "config").write_text(cfg)
    config = neat.Config(neat.DefaultGenome, neat.DefaultReproduction, neat.DefaultSpeciesSet, neat.DefaultStagnation,
                         str(tmp_path / "config"))
    config.genome_config.innovation_tracker = neat.innovation.InnovationTracker()
    state = random.getstate()
    random.seed(730)
    try:
        genome = neat.DefaultGenome(1)
        genome.configure_new(config.genome_config)
    finally:
        random.setstate(state)
    for node in genome.nodes.values():
        node.activation = "elu"
    with (tmp_path / "wide.pickle").open("wb") as fh:
        pickle.dump(genome, fh)
    return [str(tmp_path / "wide.pickle"), "--config", str(tmp_path / "config")]


def test_toolkit_verify_board_m4_wide_genome_and_libgcc_double(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """730 inputs through ``toolkit verify --board cortex-m4`` (it used to exit 2: 100 steps did not fit the
    emulated RAM); bit-identical with the fix, exit 1 with libgcc's add/sub (ROVER_LIBGCC_DOUBLE=1)."""
    import json

    from toolkit.cli import main

    args = ["verify", *_wide_elu_genome(tmp_path), "--math", "portable", "--board", "cortex-m4", "--random", "100"]
    monkeypatch.setenv("ROVER_SELFTEST_COUNT", "2000")
    assert main([*args, "--report", str(tmp_path / "new.json")]) == 0
    rep = json.loads((tmp_path / "new.json").read_text())
    assert rep["bit_identical"] and rep["targets"][0]["comparisons"] > 2 * 100
    monkeypatch.setenv("ROVER_LIBGCC_DOUBLE", "1")
    assert main([*args, "--report", str(tmp_path / "old.json")]) == 1
    old = json.loads((tmp_path / "old.json").read_text())
    assert not old["bit_identical"] and "cortex-m4-arithmetic-selftest" in old["mismatches"]


# ---------------------------------------------------------------------------------------------
# random genomes with every activation: host vs M4 in Unicorn

def test_random_genomes_every_activation_host_equals_m4() -> None:
    from codegen.verify import SPECIAL_VALUES

    aggs = ["sum", "product", "max", "min", "maxabs", "mean", "median"]
    progs = [random_program(2000 + s, ACTS[s:] + ACTS[:s], aggs if s % 2 else ["sum"], num_inputs=5,
                            num_hidden=len(ACTS), num_outputs=3, recurrent=s == 1, weight_scale=(0.7, 2.0)[s % 2])
             for s in range(4)]
    rng = random.Random(4)
    jobs = []
    for i, p in enumerate(progs):
        trace = [[rng.gauss(0.0, rng.choice((0.1, 1.0, 5.0, 30.0))) for _ in range(5)] for _ in range(25)]
        trace += [[rng.choice(SPECIAL_VALUES) if rng.random() < 0.3 else rng.gauss(0.0, 3.0) for _ in range(5)]
                  for _ in range(10)]
        trace += bands.band_inputs(p, limit=120)
        jobs.append((i, trace))
    want = vb.host_outputs_batch(progs, SPEC, jobs, cc="gcc")
    got = vb.cortex_m_outputs_batch(progs, SPEC, jobs, "cortex-m4")
    assert vm_.first_mismatch(want, got, SPEC) is None
    ref = [vm_.reference_outputs(progs[i], SPEC, [t])[0] for i, t in jobs]
    assert vm_.first_mismatch(ref, got, SPEC) is None
