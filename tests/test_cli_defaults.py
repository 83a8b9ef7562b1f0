"""Every command of the command line on its own defaults: each one runs end to end, exits 0
and writes or prints what it is for; the defaults agree across commands, and the layered ones
stand below this model's rest angle.

The one override, the same for every command: ``--n 120`` (a small system, both scenes), and
for the layered scene's commands (``layered``, ``sweep --scene layered``, ``rest-angle``)
``--lx 14`` as well (the strip on which 120 disks stand about 75 high, as the default 500 on
31.25 stand about 120). Everything else (gravity, amplitudes, grids, cycles, stresses, the
estimator, the export format) is the command's default; ``--out`` only where a command
needs it. The commands run once, in one folder, the figures and exports on the files of the
runs (about a minute on 2 cores).
"""

import contextlib
import io as text_io

import numpy as np
import pytest

from jaxcreep import io
from jaxcreep.cli import build_parser, main

SMALL = ["--n", "120"]
NARROW = ["--lx", "14"]

#: Each command's arguments: the override and, where the command needs it, --out.
COMMANDS = dict(
    homogeneous=["homogeneous", *SMALL, "--out", "run.h5"],
    layered=["layered", *SMALL, *NARROW, "--out", "slope.h5"],
    sweep=["sweep", *SMALL, "--out", "sweep.h5"],
    sweep_layered=["sweep", "--scene", "layered", *SMALL, *NARROW, "--out", "slopes.h5"],
    critical_stress=["critical-stress", *SMALL],
    rest_angle=["rest-angle", *SMALL, *NARROW],
    sensitivity=["sensitivity", *SMALL],
    plot_run=["plot", "run.h5", "--out", "run.png"],
    plot_sweep=["plot", "sweep.h5", "--out", "sweep.png"],
    plot_slope=["plot", "slope.h5", "--out", "slope.png"],
    plot_slopes=["plot", "slopes.h5", "--out", "slopes.png"],
    export_run=["export", "run.h5", "--out", "run.data"],
    export_slope=["export", "slope.h5", "--out", "slope.xyz"],
)

#: The rest angle g_x/g_y of the slope at g_y = 0.003 (N = 2000, l_x = 125, 3 seeds;
#: docs/reproduction.md); 0.135 at N = 500, l_x = 31.25.
REST_ANGLE_AT_GY_0003 = 0.093


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """Every command of COMMANDS run in order in one folder: {name: (exit status, stdout,
    stderr)}, and the folder."""
    folder = tmp_path_factory.mktemp("defaults")
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(folder)
        for name, args in COMMANDS.items():
            stdout, stderr = text_io.StringIO(), text_io.StringIO()
            with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
                code = main(args)
            out[name] = (code, stdout.getvalue(), stderr.getvalue())
    return out, folder


def _ok(ran, name) -> list[str]:
    """The lines a command printed, after checking that it exited 0."""
    code, stdout, stderr = ran[0][name]
    assert code == 0, f"{COMMANDS[name]} exited {code}: {stderr[-2000:]}"
    return stdout.strip().splitlines()


def _sweep_rows(lines, points):
    """The per-point table of a sweep: the header, then one row per point, each 'ok' (held;
    perhaps 'ok, repeats from cycle L': its state came back and it was not integrated on)."""
    start = next(i for i, line in enumerate(lines) if line.split()[:1] == ["seed"])
    rows = lines[start + 1 : start + 1 + points]
    held = [row.endswith("  ok") or "  ok, repeats from cycle " in row for row in rows]
    assert len(rows) == points and all(held), lines


def test_homogeneous_runs_its_defaults(ran):
    lines = _ok(ran, "homogeneous")
    attrs, data = io.read(ran[1] / "run.h5")
    assert attrs["scene"] == "homogeneous" and attrs["n"] == 120
    assert len(data["cycles/strain"]) == attrs["cycles"] + 1 == 13
    assert lines[-1].startswith("deps per cycle (after 2 transient cycles) = ")


def test_layered_runs_its_defaults_below_the_rest_angle(ran):
    lines = _ok(ran, "layered")
    attrs, data = io.read(ran[1] / "slope.h5")
    assert attrs["scene"] == "layered" and attrs["weight"] == "pi_r2" and attrs["gy"] == 0.003
    assert len(data["cycles/x"]) == attrs["cycles"] + 1 == 11
    assert "height   du/cycle   s.e." in lines
    profile = np.array(
        [line.split() for line in lines[lines.index("height   du/cycle   s.e.") + 1 :]]
    )
    assert len(profile) > 5 and np.isfinite(profile.astype(float)).all()


def test_sweeps_run_every_point_of_their_default_grids(ran):
    _sweep_rows(_ok(ran, "sweep"), 8)  # sigma 0.002:0.008:4 x delta 0.03,0.06
    _sweep_rows(_ok(ran, "sweep_layered"), 4)  # gx 0.00012,0.00018 x delta0 0.1,0.15
    for name in ("sweep.h5", "slopes.h5"):
        assert io.read(ran[1] / name)[0]["kind"] == "sweep"


def test_measurements_print_their_result_line(ran):
    last = {name: _ok(ran, name)[-1] for name in ("critical_stress", "rest_angle")}
    sigma_c = float(last["critical_stress"].removeprefix("sigma_c = "))
    assert 0.0 < sigma_c < 0.02  # below the default sigma_start: found from above
    ratio = float(last["rest_angle"].removeprefix("gx_over_gy = "))  # "=": the slope flowed
    assert 0.0 < ratio < 0.5
    lines = _ok(ran, "sensitivity")
    assert lines[-1].startswith("factorial (") and "d/dsigma = " in lines[-1]
    assert "d/ddelta = " in lines[-1]
    checks = [ln for ln in lines if ln.startswith("check d/d")]
    assert [ln.split(" at ")[0] for ln in checks] == ["check d/dsigma", "check d/ddelta"]


def test_plots_and_exports_write_their_files(ran):
    for name in ("plot_run", "plot_sweep", "plot_slope", "plot_slopes"):
        assert _ok(ran, name) == [f"wrote {COMMANDS[name][-1]}"]
        assert (ran[1] / COMMANDS[name][-1]).read_bytes()[:4] == b"\x89PNG"
    _ok(ran, "export_run")
    assert "120 atoms" in (ran[1] / "run.data").read_text().splitlines()  # LAMMPS data
    _ok(ran, "export_slope")
    assert (ran[1] / "slope.xyz").read_text().splitlines()[0] == "120"  # extended XYZ


def _defaults(args):
    """The parsed defaults of a command line (no run)."""
    return vars(
        build_parser(args[2] if args[1:2] == ["--scene"] else "homogeneous").parse_args(args)
    )


def test_defaults_agree_across_commands():
    """n is the same in every command; the layered commands share g_y and l_x, and their
    tilts lie well below the rest angle at that g_y (the paper's 0.01 is not the default:
    there this model's rest angle is 0.017, below every g_x of the paper's figures)."""
    runs = {
        "homogeneous": _defaults(["homogeneous", "--out", "x.h5"]),
        "sweep": _defaults(["sweep", "--out", "x.h5"]),
        "critical-stress": _defaults(["critical-stress"]),
        "sensitivity": _defaults(["sensitivity"]),
    }
    slopes = {
        "layered": _defaults(["layered", "--out", "x.h5"]),
        "sweep": _defaults(["sweep", "--scene", "layered", "--out", "x.h5"]),
        "rest-angle": _defaults(["rest-angle"]),
    }
    assert {a["n"] for a in (*runs.values(), *slopes.values())} == {500}
    for name in ("sigma", "delta"):  # the gradient is taken where the run runs
        assert runs["sensitivity"][name] == runs["homogeneous"][name]
    assert {(a["gy"], a["lx"], a["weight"]) for a in slopes.values()} == {(0.003, 31.25, "pi_r2")}
    gx = [slopes["layered"]["gx"], *map(float, slopes["sweep"]["gx"].split(","))]
    assert max(gx) / 0.003 < 0.7 * REST_ANGLE_AT_GY_0003


@pytest.mark.parametrize("args", [["layered"], ["sweep", "--scene", "layered"], ["rest-angle"]])
def test_layered_help_says_why_gy_is_not_the_papers(args, capsys):
    with pytest.raises(SystemExit):
        main([*args, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "not the paper's 0.01" in text and "--weight r2 runs the paper's 0.01" in text
