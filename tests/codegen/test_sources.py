"""Loading: the three source kinds, and a clear error naming the gene for every bad genome."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import neat
import pytest
from codegen_helpers import config, genome
from codegen_zoo import zoo_config_text

from toolkit.errors import ToolkitError
from toolkit.sources import load_source, validate_genome

REF = Path(__file__).parents[1] / "data" / "reference-genomes"
BIPEDAL = REF / "bipedal-walker" / "winner-feedforward.pickle"
BIPEDAL_CFG = REF / "bipedal-walker" / "config-feedforward"
XOR = REF / "xor-json" / "xor_winner.json"


def test_plain_pickle_with_config() -> None:
    lg = load_source(BIPEDAL, BIPEDAL_CFG)
    assert lg.kind == "pickle" and lg.feed_forward and lg.num_inputs == 24 and lg.num_outputs == 4


def test_plain_pickle_needs_config() -> None:
    with pytest.raises(ToolkitError, match="--config"):
        load_source(BIPEDAL)


def test_json_export_round_trips_through_neat() -> None:
    lg = load_source(XOR)
    assert lg.kind == "json" and lg.num_inputs == 2
    doc = json.loads(XOR.read_text())
    net = lg.network()
    assert [n[0] for n in net.node_evals] == [n["id"] for n in doc["nodes"] if n["type"] != "input"]
    for vec in ([0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 1.0]):
        out = net.activate(vec)[0]
        assert (out > 0.5) == (vec[0] != vec[1])


def test_json_from_neat_exporter_recurrent(tmp_path: Path) -> None:
    from neat.export import export_network_json

    cfg = config(2, 2, feed_forward=False)
    g = genome([(0, "tanh", "sum", 0.1, 1.0), (1, "sigmoid", "sum", 5.0, 1.0), (5, "relu", "max", 0.3, 0.7)],
               [(-1, 0, 0.9), (5, 0, 2.0), (0, 5, 1.0), (-2, 5, 0.5)])
    net = neat.nn.RecurrentNetwork.create(g, cfg)
    path = tmp_path / "rec.json"
    export_network_json(net, filepath=str(path))
    lg = load_source(path)
    assert not lg.feed_forward
    a, b = lg.network(), neat.nn.RecurrentNetwork.create(g, cfg)
    for vec in ([1.0, 2.0], [0.5, -1.0], [3.0, 3.0]):
        assert a.activate(vec) == b.activate(vec)


def _json_with(tmp_path: Path, mutate) -> Path:
    doc = json.loads(XOR.read_text())
    mutate(doc)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d["nodes"][0].update(activation={"name": "my_act", "custom": True}), "custom"),
        (lambda d: d["nodes"][0].update(activation={"name": "swish", "custom": False}), "'swish'.*not a neat-python built-in"),
        (lambda d: d["nodes"][0].update(aggregation={"name": "sum", "custom": True}), "aggregation 'sum' is a custom"),
        (lambda d: d["connections"][0].update(weight=float("nan")), "weight is nan"),
        (lambda d: d["connections"][0].update(**{"from": 777}), "missing node 777"),
        (lambda d: d.update(network_type="ctrnn"), "ctrnn"),
        (lambda d: d["topology"].update(num_inputs=3), "inputs"),
    ],
)
def test_bad_json_is_refused_clearly(tmp_path: Path, mutate, match: str) -> None:
    with pytest.raises(ToolkitError, match=match):
        load_source(_json_with(tmp_path, mutate))


def _good():
    cfg = config(3, 1)
    g = genome([(0, "tanh", "sum", 0.1, 1.0), (4, "relu", "sum", 0.0, 1.0)], [(-1, 4, 1.0), (4, 0, 1.0), (-2, 0, 0.5)])
    return g, cfg


def test_good_genome_validates() -> None:
    g, cfg = _good()
    validate_genome(g, cfg, True)


@pytest.mark.parametrize(
    ("breakit", "match"),
    [
        (lambda g: setattr(g.nodes[4], "activation", "swish"), r"node gene 4 uses activation 'swish'"),
        (lambda g: setattr(g.nodes[4], "aggregation", "sumsq"), r"node gene 4 uses aggregation 'sumsq'"),
        (lambda g: setattr(g.connections[(4, 0)], "weight", math.nan), r"connection gene \(4, 0\) weight is nan"),
        (lambda g: setattr(g.connections[(4, 0)], "weight", math.inf), r"connection gene \(4, 0\) weight is inf"),
        (lambda g: setattr(g.nodes[0], "bias", math.nan), r"node gene 0 bias is nan"),
        (lambda g: setattr(g.nodes[0], "response", "1.0"), r"node gene 0 response"),
        (lambda g: g.nodes.pop(4), r"connection gene \(-1, 4\) leads to missing node 4"),
        (lambda g: g.nodes.pop(0), r"output node 0 is missing"),
        (lambda g: g.connections.__setitem__((-7, 0), _conn((-7, 0))), r"reads input -7.*num_inputs=3.*wrong input count"),
        (lambda g: g.connections.__setitem__((0, 4), _conn((0, 4))), r"feed-forward.*cycle.*\(4, 0\)"),
        (lambda g: g.connections.__setitem__((4, -2), _conn((4, -2))), r"writes into input pin -2"),
    ],
)
def test_bad_genes_are_named(breakit, match: str) -> None:
    g, cfg = _good()
    breakit(g)
    with pytest.raises(ToolkitError, match=match):
        validate_genome(g, cfg, True)


def _conn(key):
    cg = neat.genes.DefaultConnectionGene(key, innovation=99)
    cg.weight, cg.enabled = 0.5, True
    return cg


def test_cycles_are_fine_when_recurrent() -> None:
    g, cfg = _good()
    g.connections[(0, 4)] = _conn((0, 4))
    validate_genome(g, cfg, False)


def test_custom_function_behind_a_builtin_name_is_refused() -> None:
    g, cfg = _good()
    cfg.genome_config.add_activation("tanh", lambda z: z)
    with pytest.raises(ToolkitError, match="custom function"):
        validate_genome(g, cfg, True)


def test_pickled_genome_with_unknown_activation_via_load_source(tmp_path: Path) -> None:
    g, _cfg = _good()
    g.nodes[4].activation = "my_custom"
    pk = tmp_path / "g.pkl"
    pk.write_bytes(pickle.dumps(g))
    ini = tmp_path / "c.ini"
    ini.write_text(zoo_config_text(True, 3, 1, 0))
    with pytest.raises(ToolkitError, match="node gene 4 uses activation 'my_custom'"):
        load_source(pk, ini)


def test_bundle_layout_width_must_match(tmp_path: Path) -> None:
    from toolkit.bundle import ChampionBundle

    g, _cfg = _good()
    text = zoo_config_text(True, 3, 1, 0)
    from sim.layout import make_layout

    layout = make_layout("indoor", lidar_sectors=2, num_targets=1).to_dict()  # 2 + 2 + 2 + 1 inputs
    d = ChampionBundle(g, text, layout, "indoor", 1, 1.0).to_dict()
    p = tmp_path / "b.pkl"
    p.write_bytes(pickle.dumps(d, protocol=4))
    with pytest.raises(ToolkitError, match="layout has 7 inputs but the config has num_inputs=3"):
        load_source(p)
    # a layout the toolkit did not write is refused whatever its width
    d["layout"] = {"inputs": [{"name": f"x{i}", "low": 0.0, "high": 1.0} for i in range(3)]}
    p.write_bytes(pickle.dumps(d, protocol=4))
    with pytest.raises(ToolkitError, match="bundle layout"):
        load_source(p)
