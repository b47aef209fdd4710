"""Wirings and Table I: exact counts, fan-outs, seed determinism, export, drawing, CLI."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from synbench.config import CONF_DIR
from synbench.errors import UserError
from synbench.neurons import CELLS, build_network, build_wiring
from tests.conftest import last_json

PAPER = [("ltc", "ncp", 19, 444, 1833), ("ltc", "fully", 19, 1577, 6365), ("ctrnn", "ncp", 19, 444, 482),
         ("ctrnn", "ncp", 64, 1700, 1828), ("ctrnn", "fully", 64, 8192, 8320)]


def group(g: str, name: str):
    return OmegaConf.load(CONF_DIR / g / f"{name}.yaml")


@pytest.mark.parametrize("model,wiring,size,syn,params", PAPER)
def test_table1_exact_for_many_seeds(model, wiring, size, syn, params):
    for seed in range(6):
        c = build_network(group("model", model), group("wiring", wiring), size, 64, 1, seed).counts()
        assert (c["neurons"], c["synapses"], c["params"]) == (size, syn, params), seed
        assert c["input_map_params"] == 128 and c["output_map_params"] == 2


@pytest.mark.parametrize("model,wiring,size", [("ltc", "ncp", 19), ("ctrnn", "ncp", 19), ("ltc", "fully", 19),
                                               ("sltc", "ncp", 19), ("sctrnn", "ncp", 19), ("eec", "ncp", 19),
                                               ("mixed", "ncp", 19), ("cfc", "ncp", 19), ("lstm", "ncp", 19)])
def test_params_count_equals_trainable_entries_reached_by_gradient(model, wiring, size):
    """The Table I formula must equal the number of cell parameter entries that actually influence the output."""
    net = build_network(group("model", model), group("wiring", wiring), size, 64, 1, 3).double()
    net.fast = False
    u = torch.randn(3, 4, 64, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    _, x, _ = net(u)
    w = torch.randn(x.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    (x * w).sum().backward()
    reached = sum(int((p.grad != 0).sum()) for p in net.cell.parameters())
    assert reached == net.counts()["params"]


def test_ncp_fanouts_exact_and_recurrent_without_replacement():
    for size, (ni, nc, fs, fi, rec, mf) in {19: (12, 6, 6, 4, 6, 6), 64: (42, 21, 20, 9, 21, 21)}.items():
        for seed in range(8):
            w = build_wiring(group("wiring", "ncp"), size, 64, seed)
            inter, command, motor = w.layers["inter"], w.layers["command"], w.layers["motor"]
            assert (len(inter), len(command), motor) == (ni, nc, [0])
            A = np.abs(w.adjacency)
            S = A[size:]                                          # sensory rows
            assert (S[:, inter].sum(1) == fs).all() and S[:, command + motor].sum() == 0
            assert (A[inter][:, command].sum(1) == fi).all() and A[inter][:, inter + motor].sum() == 0
            assert A[np.ix_(command, command)].sum() == rec       # distinct (src, dst) pairs
            assert (A[command][:, motor].sum(0) == mf).all() and A[motor].sum() == 0
            assert (S[:, inter].sum(0) > 0).all() and (A[inter][:, command].sum(0) > 0).all()
            assert set(np.unique(w.adjacency)) <= {-1, 0, 1} and w.adjacency.dtype == np.int8


def test_same_seed_same_adjacency_for_every_cell_and_different_seed_differs():
    for wiring in ("ncp", "fully", "random"):
        adj = [build_network(group("model", m), group("wiring", wiring), 19, 64, 1, 5).wiring.adjacency
               for m in CELLS]
        assert all(np.array_equal(adj[0], a) for a in adj[1:])
        other = build_wiring(group("wiring", wiring), 19, 64, 6).adjacency
        assert not np.array_equal(adj[0], other)
        assert np.array_equal(adj[0], build_wiring(group("wiring", wiring), 19, 64, 5).adjacency)


def test_plain_dict_configs_use_the_spec_presets():
    a = build_wiring({"name": "ncp"}, 19, 64, 4).adjacency
    assert np.array_equal(a, build_wiring(group("wiring", "ncp"), 19, 64, 4).adjacency)
    assert build_network({"name": "ctrnn"}, {"name": "ncp"}, 64).counts()["params"] == 1828


def _signs(mats) -> np.ndarray:
    a = np.concatenate([np.asarray(m).ravel() for m in mats])
    return a[a != 0]


def _same_draw(ours: np.ndarray, theirs: np.ndarray, p: float) -> None:
    """Excitatory fractions agree with each other and with p within 4 binomial standard errors."""
    fo, ft = (ours > 0).mean(), (theirs > 0).mean()
    se = np.sqrt(p * (1 - p) * (1 / ours.size + 1 / theirs.size))
    assert abs(fo - ft) < 4 * se and abs(fo - p) < 4 * np.sqrt(p * (1 - p) / ours.size), (fo, ft, p)


def test_polarity_draw_matches_ncps_wiring_classes_over_many_seeds():
    """ncps's FullyConnected and Random draw choice([-1, 1, 1]) (2/3 excitatory), its NCP choice([-1, 1])."""
    nw = pytest.importorskip("ncps.wirings")
    seeds = range(40)
    theirs = {"fully": [], "random": [], "ncp": []}
    for s in seeds:
        for name, w in (("fully", nw.FullyConnected(19, 1, erev_init_seed=s)),
                        ("random", nw.Random(19, 1, sparsity_level=0.75, random_seed=s)),
                        ("ncp", nw.NCP(12, 6, 1, 6, 4, 6, 6, seed=s))):
            w.build(64)
            theirs[name] += [w.adjacency_matrix, w.sensory_adjacency_matrix]
    for name, p in (("fully", 2 / 3), ("random", 2 / 3), ("ncp", 1 / 2)):
        ours = _signs(build_wiring(group("wiring", name), 19, 64, s).adjacency for s in seeds)
        _same_draw(ours, _signs(theirs[name]), p)


def test_fully_and_random():
    w = build_wiring(group("wiring", "fully"), 19, 64, 0)
    assert w.synapses == 83 * 19 and set(w.layers) == {"all", "motor"}
    cfg = OmegaConf.merge(group("wiring", "fully"), {"self_connections": False})
    assert build_wiring(cfg, 19, 64, 0).synapses == 83 * 19 - 19
    r = build_wiring(OmegaConf.merge(group("wiring", "random"), {"density": 0.3}), 10, 8, 0)
    assert r.synapses == round(0.3 * 18 * 10)


def test_polarity_has_both_signs_and_ltc_reversal_potential_follows_it():
    net = build_network(group("model", "ltc"), group("wiring", "ncp"), 19, 64, 1, 0)
    adj = net.wiring.adjacency
    assert (adj == 1).sum() > 100 and (adj == -1).sum() > 100
    assert torch.equal(net.cell.erev.detach(), torch.as_tensor(adj[:19], dtype=torch.float32))


def test_unknown_names_list_valid_ones():
    with pytest.raises(UserError, match="valid: fully, ncp, random"):
        build_wiring({"name": "star"}, 19)
    with pytest.raises(UserError, match="valid: cfc, ctrnn, eec, lrc, lstm, ltc, mixed, sctrnn, sltc"):
        build_network({"name": "gru"}, group("wiring", "ncp"), 19)
    with pytest.raises(UserError, match="valid sizes: 19, 64"):
        build_wiring(group("wiring", "ncp"), 30)
    with pytest.raises(UserError, match="valid: euler, fused, rk4, saturated_euler"):
        build_network({"name": "ltc", "solver": "heun"}, group("wiring", "ncp"), 19)
    with pytest.raises(UserError, match="saturated cell"):
        build_network({"name": "ltc", "solver": "saturated_euler"}, group("wiring", "ncp"), 19)


def test_adjacency_frame_round_trip(tmp_path):
    from synbench.io import read_parquet, write_parquet
    w = build_wiring(group("wiring", "ncp"), 19, 64, 2)
    write_parquet(w.to_frame(), tmp_path / "a.parquet")
    df = read_parquet(tmp_path / "a.parquet")
    assert len(df) == 444
    back = np.zeros_like(w.adjacency)
    back[df.src, df.dst] = df.polarity
    assert np.array_equal(back, w.adjacency)
    assert set(df.src_layer) == {"sensory", "inter", "command"} and set(df.dst_layer) == {"inter", "command", "motor"}


def _colour_fractions(path):
    import matplotlib.image as mpimg
    img = mpimg.imread(path)[..., :3]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    green = (g > r + 0.2) & (g > b + 0.1)
    red = (r > g + 0.3) & (r > b + 0.3)
    return img.shape, green.mean(), red.mean()


def test_drawing_distinguishes_excitatory_and_inhibitory(tmp_path):
    from synbench.neurons.draw import draw_wiring
    w = build_wiring(group("wiring", "ncp"), 19, 64, 0)
    p = draw_wiring(w, tmp_path / "w.png")
    shape, green, red = _colour_fractions(p)
    assert shape[0] > 300 and shape[1] > 500
    assert green > 0.002 and red > 0.002          # both kinds of synapse visible
    w.adjacency[w.adjacency < 0] = 1                # all excitatory -> no red lines
    _, _, red_only_exc = _colour_fractions(draw_wiring(w, tmp_path / "e.png"))
    assert red_only_exc < red / 10


def test_cli_wiring_writes_png_and_parquet(cli, root):
    r = cli("wiring", "model=ltc", "wiring=ncp", "size=19", f"root={root}", "--json")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    assert (out["synapses"], out["params"], out["neurons"]) == (444, 1833, 19)
    png = root / "results" / "figures" / "wiring-ltc-ncp19.png"
    assert png.stat().st_size > 20_000 and (root / "results" / "figures" / "wiring-ltc-ncp19.parquet").exists()
    assert "1833" in r.stdout and "444" in r.stdout


def test_cli_table1_json(cli, root):
    r = cli("wiring", "--table", "--json", f"root={root}")
    assert r.returncode == 0, r.stderr
    rows = last_json(r.stdout)["table1"]
    assert [(x["model"], x["wiring"], x["neurons"], x["synapses"], x["params"]) for x in rows] == \
        [(m, w, s, syn, p) for m, w, s, syn, p in PAPER]
    assert not any(root.iterdir())                  # --table writes nothing


def test_cli_unknown_model_exit_2_one_line(cli, root):
    r = cli("wiring", "model=gru", f"root={root}")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "ltc" in r.stderr
