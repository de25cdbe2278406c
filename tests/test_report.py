"""formation.report: plots and the HTML report from a synthetic run directory."""

from __future__ import annotations

import json
import math
import shutil
import struct
import time
from pathlib import Path

import numpy as np
import pytest

from formation import report
from formation.cli import main
from scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "configs" / "scenario1.yaml"
ALL_PLOTS = ["paths_3d.png", "snapshots.png", "leader_vs_centroid.png", "edge_errors.png",
             "commands_x.png", "commands_y.png", "commands_z.png", "human.png"]

SUMMARY = {
    "mission_complete": True,
    "waypoints_reached_s": [21.25, 38.5, None],
    "duration_s": 200.0,
    "max_bound_ratio": 0.8731,
    "final_edge_error_max_m": 0.0213,
    "min_pair_distance_m": 0.4125,  # below d_low (scenario 1: 1.6 m): the one FAIL of the table
    "max_leader_distance_m": 2.1034,
    "min_obstacle_clearance_m": 1.2345,
    "min_altitude_m": 4.5678,
    "max_speed_m_s": 2.3456,
    "human_input_s": 20.0,
    "feedforward": "all",
    "source": "truth",
}


def make_run(d: Path, duration_s: float = 60.0, rate_hz: float = 20.0) -> dict[str, np.ndarray]:
    """A plausible run: the leader flies start -> waypoints, followers converge onto the tetrahedron."""
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(SCENARIO, d / "scenario.yaml")
    sc = load_scenario(SCENARIO)
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    knots = np.array([sc.navigation.start_m, *sc.navigation.waypoints_m])
    s = np.linspace(0, 1, len(knots))
    u = 0.5 - 0.5 * np.cos(np.pi * t / duration_s)  # smooth start and stop
    leader = np.stack([np.interp(u, s, knots[:, a]) for a in range(3)], axis=1)
    offsets = np.asarray(sc.formation.offsets_m)
    n = len(offsets)
    rng = np.random.default_rng(1)
    wobble = rng.normal(0, 0.4, (n, 3)) * np.array([[0.0], [1], [1], [1], [1]])
    pos = leader[:, None, :] + offsets[None] + np.exp(-0.3 * t)[:, None, None] * wobble[None]
    T = len(t)
    tt = np.repeat(t, n)
    ids = np.tile(np.arange(n), T)
    flat = pos.reshape(-1, 3)
    np.savetxt(d / "trajectory.csv", np.column_stack([tt, ids, flat]), delimiter=",",
               header="t_s,id,x_m,y_m,z_m", comments="", fmt=["%.3f", "%d", "%.4f", "%.4f", "%.4f"])

    f = sc.formation
    rows = []
    for e in f.edges:
        dist = np.linalg.norm(pos[:, e.i] - pos[:, e.j], axis=1)
        err = dist - e.distance_m
        decay = np.exp(-f.lambda_per_s * t)
        rho_low = (e.distance_m - f.d_low_m - f.rho_inf_m) * decay + f.rho_inf_m
        rho_up = (f.d_up_m - e.distance_m - f.rho_inf_m) * decay + f.rho_inf_m
        rows.append(np.column_stack([t, np.full(T, e.i), np.full(T, e.j), dist, err, rho_low, rho_up]))
    edges = np.stack(rows, axis=1).reshape(-1, 7)  # time-major, like the logger
    np.savetxt(d / "edges.csv", edges, delimiter=",", header="t_s,i,j,distance_m,error_m,rho_low_m,rho_up_m",
               comments="", fmt="%.5f")

    vel = np.gradient(pos, t, axis=0)
    human = np.zeros((T, 3))
    human[(t >= 20) & (t < 40), 1] = 1.0
    weight = np.clip((np.abs(t - 30) - 2) / 3, 0, 1)  # dips near a (pretend) obstacle
    cmd = np.column_stack([tt, ids, vel.reshape(-1, 3), np.repeat(human, n, axis=0), np.repeat(weight, n)])
    np.savetxt(d / "commands.csv", cmd, delimiter=",",
               header="t_s,id,vx_m_s,vy_m_s,vz_m_s,human_x_m_s,human_y_m_s,human_z_m_s,human_weight",
               comments="", fmt="%.5f")
    (d / "summary.json").write_text(json.dumps(SUMMARY))
    return {"t": t, "pos": pos, "vel": vel, "human": human, "weight": weight, "edges": edges}


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def drawn(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path], list[str], dict]:
    d = tmp_path_factory.mktemp("run")
    truth = make_run(d, duration_s=200.0, rate_hz=20.0)  # the size the issue asks to draw in seconds
    notes: list[str] = []
    start = time.perf_counter()
    written = report.write_plots(d, notes=notes)
    truth["elapsed_s"] = time.perf_counter() - start
    return d, written, notes, truth


def test_every_plot_is_a_real_png(drawn) -> None:
    d, written, notes, _ = drawn
    assert [p.name for p in written] == ALL_PLOTS
    assert notes == []
    for name in ALL_PLOTS:
        p = d / name
        w, h = png_size(p)
        assert w >= 1000 and h >= 500, (name, w, h)
        assert p.stat().st_size > 30_000, name  # a blank canvas of this size compresses far below that


def test_load_run_pivots_rows_into_arrays(drawn) -> None:
    d, _, _, truth = drawn
    run = report.load_run(d)
    assert run.positions.shape == (len(truth["t"]), 5, 3)
    np.testing.assert_allclose(run.positions, truth["pos"], atol=6e-5)  # written with 4 decimals
    np.testing.assert_allclose(run.centroid, truth["pos"].mean(axis=1), atol=6e-5)
    assert run.leader == 0 and list(run.ids) == [0, 1, 2, 3, 4]
    assert run.edge_pairs is not None and len(run.edge_pairs) == 10
    # in the order of the file (= the config), not sorted
    assert [tuple(p) for p in run.edge_pairs[:5]] == [(1, 0), (2, 0), (3, 0), (4, 0), (1, 2)]
    assert run.edge_error is not None and run.edge_error.shape == (len(truth["t"]), 10)
    assert run.rho_low is not None and run.rho_up is not None
    # edge (1, 0) of scenario 1 at t = 0: rho_low = d* - d_low, rho_up = d_up - d* (3.061862 - 1.6, 6.5 - 3.061862)
    k = [tuple(p) for p in run.edge_pairs].index((1, 0))
    assert run.rho_low[0, k] == pytest.approx(3.061862 - 1.6, abs=1e-4)
    assert run.rho_up[0, k] == pytest.approx(6.5 - 3.061862, abs=1e-4)
    assert run.human is not None and run.human_weight is not None
    np.testing.assert_allclose(run.human, truth["human"], atol=1e-5)
    np.testing.assert_allclose(run.human_weight, truth["weight"], atol=1e-5)
    assert run.commands is not None
    np.testing.assert_allclose(run.commands, truth["vel"], atol=1e-4)


def test_html_shows_every_plot_and_the_summary(drawn) -> None:
    d, _, _, _ = drawn
    out = report.write_report_html(d)
    assert out == d / "report.html"
    text = out.read_text()
    for name in ALL_PLOTS:
        assert f'src="{name}"' in text  # relative link beside the page
    assert "<script" not in text.lower() and "http" not in text.lower()  # offline, no JS
    for value in ("0.873", "0.021", "0.412", "2.103", "1.234", "4.568", "2.346", "200.0", "w1: 21.2",
                  "not reached"):
        assert value in text, value
    assert "m/s" in text and "<td>m</td>" in text
    # min pair distance 0.4125 < d_low = 1.6 and waypoint 3 not reached: exactly two failures
    assert text.count('class="FAIL"') == 2
    assert text.count('class="pass"') == 5
    assert "scenario1" in text


def test_missing_commands_draws_the_rest_and_says_so(tmp_path: Path) -> None:
    make_run(tmp_path, duration_s=20.0)
    (tmp_path / "commands.csv").unlink()
    (tmp_path / "summary.json").unlink()
    notes: list[str] = []
    written = report.write_plots(tmp_path, notes=notes)
    assert [p.name for p in written] == ALL_PLOTS[:4]
    assert any("commands.csv" in n for n in notes) and any("summary.json" in n for n in notes)
    text = report.write_report_html(tmp_path, title="partial run").read_text()
    assert "<title>partial run</title>" in text
    assert "commands.csv is not in the run directory" in text
    assert "plot human.png was not drawn" in text
    assert "summary.json is missing" in text


def test_without_scenario_and_edges_still_draws(tmp_path: Path) -> None:
    make_run(tmp_path, duration_s=10.0)
    (tmp_path / "scenario.yaml").unlink()
    (tmp_path / "edges.csv").unlink()
    (tmp_path / "commands.csv").unlink()
    notes: list[str] = []
    written = report.write_plots(tmp_path, notes=notes)
    assert [p.name for p in written] == ALL_PLOTS[:3]
    assert all(png_size(p)[0] >= 1000 for p in written)
    assert len(notes) == 3
    assert any("scenario.yaml" in n for n in notes) and any("edges.csv" in n for n in notes)


def _write(d: Path, name: str, text: str) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_text(text)
    return d / name


GOOD_HEADER = "t_s,id,x_m,y_m,z_m\n"


@pytest.mark.parametrize("text, line, fragment", [
    ("", None, "empty file"),
    ("\n\n", None, "empty file"),
    (GOOD_HEADER, 2, "no data rows"),
    ("t_s,id,x_m,y_m\n0,0,1,2\n", 1, "no column 'z_m'"),
    (GOOD_HEADER + "0,0,1,2,3\n0,1,1,2,3\n0.05,0,1,abc,3\n", 4, "column 'y_m' is not a number: 'abc'"),
    (GOOD_HEADER + "0,0,1,2,3\n\n0,1,1,2\n", 4, "has 4 fields"),
    (GOOD_HEADER + "0,0,1,2,3\n0,1,1,nan,3\n", 3, "'y_m' is not a finite number"),
    (GOOD_HEADER + "0,0.5,1,2,3\n1,0.5,1,2,3\n", None, "integer vehicle ids"),
    (GOOD_HEADER + "0,0,1,2,3\n0,1,1,2,3\n", None, "at least 2 logged times"),
])
def test_malformed_trajectory_names_file_and_line(tmp_path: Path, text: str, line: int | None,
                                                  fragment: str) -> None:
    p = _write(tmp_path, "trajectory.csv", text)
    with pytest.raises(report.RunDataError) as info:
        report.load_run(tmp_path)
    msg = str(info.value)
    assert str(p) in msg and fragment in msg
    assert info.value.line == line
    if line is not None:
        assert f"line {line}" in msg


def test_malformed_optional_files(tmp_path: Path) -> None:
    make_run(tmp_path, duration_s=2.0)
    good = (tmp_path / "edges.csv").read_text().splitlines()
    good[5] = good[5].replace(",", ";", 1)
    (tmp_path / "edges.csv").write_text("\n".join(good) + "\n")
    with pytest.raises(report.RunDataError, match=r"edges\.csv, line 6: has 6 fields"):
        report.load_run(tmp_path)
    make_run(tmp_path, duration_s=2.0)
    (tmp_path / "summary.json").write_text('{"duration_s": 1.0,\n "x": }')
    with pytest.raises(report.RunDataError, match=r"summary\.json, line 2: not valid JSON"):
        report.load_run(tmp_path)
    with pytest.raises(report.RunDataError, match=r"summary\.json, line 2"):
        report.write_report_html(tmp_path)
    make_run(tmp_path, duration_s=2.0)
    cmd = (tmp_path / "commands.csv").read_text().splitlines()
    cmd.append("2.0,9,0,0,0,0,0,0,1")  # a vehicle that is not in trajectory.csv
    (tmp_path / "commands.csv").write_text("\n".join(cmd) + "\n")
    with pytest.raises(report.RunDataError, match=r"commands\.csv: vehicle id 9"):
        report.load_run(tmp_path)


def test_envelope_keeps_spikes_and_snapshots_spread() -> None:
    n = 100_000
    y = np.zeros(n)
    y[12_345] = 5.0
    y[77_777] = -3.0
    idx = report.envelope_indices(n, 3000, y)
    assert len(idx) <= 3100 and 12_345 in idx and 77_777 in idx and idx[0] == 0 and idx[-1] == n - 1
    assert np.all(np.diff(idx) > 0)
    assert len(report.envelope_indices(n, 3000)) == 3000
    assert list(report.envelope_indices(50, 3000)) == list(range(50))
    times = np.arange(0, 200.0001, 0.05)
    snaps = report.snapshot_indices(times, 12)
    assert len(snaps) == 12 and snaps[0] == 0 and snaps[-1] == len(times) - 1
    np.testing.assert_allclose(np.diff(times[snaps]), 200 / 11, atol=0.05)


def test_cli_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    assert "has no trajectory.csv" in capsys.readouterr().err
    d = tmp_path / "run"
    make_run(d, duration_s=5.0)
    for name in ("edges.csv", "commands.csv"):  # fewer plots: this test is about the exit codes
        (d / name).unlink()
    assert main(["report", str(d), "--html"]) == 0
    captured = capsys.readouterr()
    assert captured.out.split() == [str(d / name) for name in ALL_PLOTS[:3]] + [str(d / "report.html")]
    assert "note: edges.csv is missing" in captured.err
    _write(d, "trajectory.csv", GOOD_HEADER + "0,0,1,2,3\n0,1,x,2,3\n")
    assert main(["report", str(d)]) == 2
    assert "trajectory.csv, line 3" in capsys.readouterr().err


def test_a_200_s_run_draws_every_plot(drawn) -> None:
    # how long it takes is printed, not asserted (a timed unit test fails on a busy machine; ~4 s here)
    _, written, _, truth = drawn
    assert len(truth["t"]) == 4001 and len(written) == 8
    print(f"a 200 s run (4001 rows) drew {len(written)} plots in {truth['elapsed_s']:.1f} s")


def test_header_only_optional_files_are_notes_not_errors(tmp_path: Path) -> None:
    # what a run that stopped before the formation engaged leaves behind
    make_run(tmp_path, duration_s=3.0)
    for name in ("edges.csv", "commands.csv"):
        header = (tmp_path / name).read_text().splitlines()[0]
        (tmp_path / name).write_text(header + "\n")
    notes: list[str] = []
    written = report.write_plots(tmp_path, notes=notes)
    assert [p.name for p in written] == ALL_PLOTS[:3]
    assert notes == ["edges.csv has no data rows: no edge-error plot",
                     "commands.csv has no data rows: no velocity-command or human-command plots"]
    text = report.write_report_html(tmp_path).read_text()
    assert "input file edges.csv has no data rows" in text and "input file commands.csv has no data rows" in text
    (tmp_path / "trajectory.csv").write_text(GOOD_HEADER)
    with pytest.raises(report.RunDataError, match=r"trajectory\.csv, line 2: no data rows"):
        report.write_plots(tmp_path)


# -- issue 15: re-plans and lost vehicles ------------------------------------------------------------------

LOST, T_LOSS, T_REPLAN = 2, 20.0, 21.0


def make_replanned_run(d: Path) -> None:
    """make_run, then vehicle 2 lost at 20 s and the rest re-planned at 21 s (segment 1: the K4 of 0, 1, 3, 4,
    bounds restarted at 21 s); edges.csv with its segment column, segments.json beside it; no edge rows
    during the hold between the loss and the re-plan."""
    import rundir

    truth = make_run(d, duration_s=60.0)
    sc = load_scenario(SCENARIO)
    f = sc.formation
    t, pos = truth["t"], truth["pos"]
    pos[t >= T_LOSS, LOST, 2] -= np.clip(t[t >= T_LOSS] - T_LOSS, 0, 8)  # it comes down, away from the rest
    rundir.write_trajectory_csv(d / "trajectory.csv", t, pos)
    all_edges = [(e.i, e.j, e.distance_m) for e in f.edges]
    kept = [e for e in all_edges if LOST not in e[:2]]
    lines = [rundir.EDGES.header]
    for k, tk in enumerate(t):
        if T_LOSS < tk < T_REPLAN:
            continue
        seg, t0, edges = (0, 0.0, all_edges) if tk <= T_LOSS else (1, T_REPLAN, kept)
        decay = math.exp(-f.lambda_per_s * (tk - t0))
        for i, j, ds in edges:
            dist = float(np.linalg.norm(pos[k, i] - pos[k, j]))
            rl = (ds - f.d_low_m - f.rho_inf_m) * decay + f.rho_inf_m
            ru = (f.d_up_m - ds - f.rho_inf_m) * decay + f.rho_inf_m
            lines.append(f"{tk:.3f},{i},{j},{dist:.5f},{dist - ds:.5f},{rl:.5f},{ru:.5f},{seg}")
    (d / "edges.csv").write_text("\n".join(lines) + "\n")
    bounds = {"d_low_m": f.d_low_m, "d_up_m": f.d_up_m, "rho_inf_m": f.rho_inf_m, "lambda_per_s": f.lambda_per_s,
              "upper_bound": "corrected"}
    rundir.write_segments(d / rundir.SEGMENTS_JSON, {
        "n": 5,
        "segments": [
            {"index": 0, "t0_s": 0.0, "t_end_s": T_LOSS, "vehicles": [0, 1, 2, 3, 4], "leader": 0,
             "edges": [[i, j] for i, j, _ in all_edges], "d_star_m": [x for *_, x in all_edges], **bounds,
             "outcome": "initial", "lost": [], "reason": "engaged"},
            {"index": 1, "t0_s": T_REPLAN, "t_end_s": None, "vehicles": [0, 1, 3, 4], "leader": 0,
             "edges": [[i, j] for i, j, _ in kept], "d_star_m": [x for *_, x in kept], **bounds,
             "outcome": "kept", "lost": [LOST], "reason": "vehicle 3 lost; the K4 of the rest is rigid"}],
        "losses": [{"id": LOST, "sysid": 3, "t_s": T_LOSS, "reason": "vehicle 3 lost", "landed_t_s": 29.0}],
        "final": "completed"})


def _capture(monkeypatch: pytest.MonkeyPatch) -> dict[str, object]:
    from formation.report import plotting

    figs: dict[str, object] = {}
    real = plotting._save

    def keep(fig: object, path: Path) -> Path:
        figs[path.name] = fig
        return real(fig, path)

    monkeypatch.setattr(plotting, "_save", keep)
    return figs


def _draw(d: Path) -> None:
    """The three plots segments.json changes (write_plots draws them the same way, and five more)."""
    from formation.report import plotting

    run = report.load_run(d)
    plotting.plot_edge_errors(run, d / "edge_errors.png")
    plotting.plot_paths_3d(run, d / "paths_3d.png")
    plotting.plot_snapshots(run, d / "snapshots.png")


def _vlines(ax) -> list[tuple[float, str]]:  # type: ignore[no-untyped-def]
    """(x, linestyle) of every vertical line (axvline) of an axes."""
    out = []
    for ln in ax.get_lines():
        x = np.asarray(ln.get_xdata(), dtype=float)
        if len(x) == 2 and x[0] == x[1] and tuple(ln.get_ydata()) == (0, 1):
            out.append((float(x[0]), ln.get_linestyle()))
    return out


def test_replanned_run_marks_replans_segments_and_lost_paths(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = tmp_path / "run"
    make_replanned_run(d)
    run = report.load_run(d)
    assert run.segments is not None and run.edge_segment is not None
    assert sorted(set(run.edge_segment.tolist())) == [0, 1]
    figs = _capture(monkeypatch)
    _draw(d)
    axes = figs["edge_errors.png"].get_axes()  # type: ignore[attr-defined]
    pairs = [tuple(p) for p in run.edge_pairs]  # type: ignore[union-attr]
    # every edge panel: the re-plan at 21 s (solid) and the loss at 20 s (dotted)
    assert all(sorted(_vlines(ax)) == [(T_LOSS, ":"), (T_REPLAN, "-")] for ax in axes[:len(pairs)])
    blue = [ln for ln in axes[pairs.index((1, 0))].get_lines() if ln.get_color() == "tab:blue"]
    assert len(blue) == 2  # edge (1, 0) flies both segments: drawn as two pieces, each on its own bounds
    t1 = np.asarray(blue[1].get_xdata())
    assert t1.min() == pytest.approx(T_REPLAN)
    up1 = [ln for ln in axes[pairs.index((1, 0))].get_lines() if ln.get_color() == "tab:red"][1]
    assert np.asarray(up1.get_ydata())[0] == pytest.approx(6.5 - 3.061862, abs=1e-4)  # rho_up(0) again at 21 s
    lost_panel = axes[pairs.index((2, 0))]
    lost_blue = [ln for ln in lost_panel.get_lines() if ln.get_color() == "tab:blue"]
    assert np.nanmax(np.asarray(lost_blue[0].get_xdata(), dtype=float)) <= T_LOSS + 1e-9  # no rows after its loss
    ax3d = figs["paths_3d.png"].get_axes()[0]  # type: ignore[attr-defined]
    dashed = [ln for ln in ax3d.get_lines() if ln.get_linestyle() == "--" and ln.get_color() == "0.5"]
    assert len(dashed) == 1
    labels = [ln.get_label() for ln in ax3d.get_lines()]
    assert "Q2, lost at t = 20.0 s (dashed grey after)" in labels


def test_run_without_segments_renders_as_before(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No segments.json: no re-plan lines, no dashed paths, and an edges.csv with a segment column of zeros
    draws byte for byte the same PNGs as the same file without that column (files from before it)."""
    old, new = tmp_path / "old", tmp_path / "new"
    make_run(old, duration_s=30.0)
    make_run(new, duration_s=30.0)
    lines = (new / "edges.csv").read_text().splitlines()
    (new / "edges.csv").write_text("\n".join([lines[0] + ",segment"] + [ln + ",0" for ln in lines[1:]]) + "\n")
    figs = _capture(monkeypatch)
    _draw(old)
    assert all(_vlines(ax) == [] for ax in figs["edge_errors.png"].get_axes())  # type: ignore[attr-defined]
    ax3d = figs["paths_3d.png"].get_axes()[0]  # type: ignore[attr-defined]
    assert not [ln for ln in ax3d.get_lines() if ln.get_linestyle() == "--"]
    _draw(new)
    for name in ("edge_errors.png", "paths_3d.png", "snapshots.png"):
        assert (old / name).read_bytes() == (new / name).read_bytes(), name
