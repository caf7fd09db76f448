"""Large teams write the final routing sparse; the figures still draw it."""

from pathlib import Path

import numpy as np
import pytest

import covcomm.sinks.timeseries as timeseries_module
from covcomm.run import run_scenario
from covcomm.scenario import apply_overrides, load_scenario


def _run(tmp_path: Path, name: str) -> dict:
    s = apply_overrides(load_scenario("guarded-fast"), ["trace.enabled=false"])
    res = run_scenario(s, world="kinematic", out_dir=tmp_path / name, duration_s=0.5)
    with np.load(res.out_dir / "timeseries.npz") as z:
        return {k: z[k] for k in z.files}


def test_routing_final_is_sparse_above_the_threshold(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    full = _run(tmp_path, "dense")
    assert full["routing_final"].shape == (14, 16)
    monkeypatch.setattr(timeseries_module, "DENSE_ROUTING_MAX", 10)
    sparse = _run(tmp_path, "sparse")
    assert "routing_final" not in sparse
    src, dst = sparse["routing_final_src"], sparse["routing_final_dst"]
    t = sparse["routing_final_T"]
    assert src.shape == dst.shape == t.shape
    rebuilt = np.zeros((14, 16))
    rebuilt[src, dst] = t
    np.testing.assert_array_equal(rebuilt, full["routing_final"])  # same run, same routes
    assert (tmp_path / "sparse" / "figures" / "network.png").is_file()


def _links_from_full_tables(run, k: int, final: bool) -> tuple[np.ndarray, np.ndarray]:
    """The network figure's links by the (N+K)² tables: every pair, T_ij R_ij + T_ji R_ji."""
    x, aps = run.series["positions"][k], run.series["access_points"]
    nodes = np.concatenate([x, aps])
    n, m = x.shape[0], nodes.shape[0]
    rel = run.scenario.channel().reliability(
        np.linalg.norm(nodes[:, None, :] - nodes[None, :, :], axis=-1)
    )
    rel[n:, n:] = 0.0
    np.fill_diagonal(rel, 0.0)
    if final:
        t = np.zeros((m, m))
        t[:n] = run.series["routing_final"]
        w = t * rel
        w = w + w.T
    else:
        w = rel
    i, j = np.nonzero(np.triu(w > 1e-6, k=1))
    return np.stack([i, j], axis=1), w[i, j]


def test_network_links_match_the_full_tables_dense_or_sparse(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from covcomm.report.data import load_run
    from covcomm.report.network import _nodes_and_links

    s = apply_overrides(load_scenario("guarded-fast"), ["trace.enabled=false"])
    run_scenario(s, world="kinematic", out_dir=tmp_path / "dense", duration_s=0.5, figures=False)
    monkeypatch.setattr(timeseries_module, "DENSE_ROUTING_MAX", 10)
    run_scenario(s, world="kinematic", out_dir=tmp_path / "sparse", duration_s=0.5, figures=False)
    dense, sparse = load_run(tmp_path / "dense"), load_run(tmp_path / "sparse")
    last = dense.rows - 1
    for k, final in ((0, False), (last, False), (last, True)):
        pairs, w = _links_from_full_tables(dense, k, final)
        assert len(pairs) > 14  # a connected team: more links than robots
        for run in (dense, sparse):
            got_pairs, got_w, _ = _nodes_and_links(run, run.scenario, k, final)
            np.testing.assert_array_equal(got_pairs, pairs)
            np.testing.assert_allclose(got_w, w, rtol=1e-12, atol=0)


def test_network_links_skip_robots_without_a_position(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A robot whose position is NaN (a failed run) has no links; the others keep theirs, with
    their own indices, on the k-d tree path of large teams too."""
    import covcomm.channel as channel_module
    from covcomm.report.data import load_run
    from covcomm.report.network import _nodes_and_links

    s = apply_overrides(load_scenario("guarded-fast"), ["trace.enabled=false"])
    run_scenario(s, world="kinematic", out_dir=tmp_path / "r", duration_s=0.2, figures=False)
    run = load_run(tmp_path / "r")
    full_pairs, full_w = _links_from_full_tables(run, 0, False)
    run.series["positions"] = run.series["positions"].copy()
    run.series["positions"][0, 3] = np.nan
    keep = (full_pairs != 3).all(axis=1)
    for dense_max in (channel_module._DENSE_MAX, 0):  # the dense table, then the k-d tree
        monkeypatch.setattr(channel_module, "_DENSE_MAX", dense_max)
        pairs, w, _ = _nodes_and_links(run, run.scenario, 0, False)
        np.testing.assert_array_equal(pairs, full_pairs[keep])
        np.testing.assert_allclose(w, full_w[keep], rtol=1e-12, atol=0)
