"""The command line at its edges: every option documented with its default, bad values named
with exit status 2, failures with exit status 1 and a message, never a traceback."""

import argparse

import pytest

from jaxcreep import runner
from jaxcreep.cli import build_parser, main

SUBCOMMANDS = ("homogeneous", "layered", "sweep", "critical-stress", "rest-angle", "sensitivity")


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_option_has_help_and_a_shown_default(command):
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    sub = action.choices[command]
    assert issubclass(sub.formatter_class, argparse.ArgumentDefaultsHelpFormatter)
    formatter = sub.formatter_class(sub.prog)
    text = sub.format_help()
    for opt in sub._actions:
        if opt.dest == "help":
            continue
        assert opt.help, f"{command} {opt.option_strings} has no help line"
        assert opt.option_strings[0] in text
        if not opt.required and opt.default is not None:
            assert "(default: %(default)s)" in formatter._get_help_string(opt), opt.dest


def test_layered_sweep_has_its_own_grid_options(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--scene", "layered", "--help"])
    text = capsys.readouterr().out
    assert "--gx" in text and "--delta0" in text and "--y0" in text and "--sigma " not in text


@pytest.mark.parametrize(
    "args, message",
    [
        (["homogeneous", "--n", "100", "--cycles", "1", "--transient", "1"], "transient must be"),
        (["homogeneous", "--n", "100", "--delta", "1.5"], "delta must be in"),
        (["homogeneous", "--n", "100", "--chunk", "0"], "chunk must be"),
        (
            ["homogeneous", "--n", "100", "--solver", "overdamped", "--period", "0.1"],
            "period must be in",
        ),
        (
            ["homogeneous", "--n", "100", "--solver", "slow-shift", "--shift-step", "0"],
            "shift_step must be in",
        ),
        (
            ["homogeneous", "--n", "100", "--solver", "fire", "--eta", "0.3"],
            "eta: no option of solver 'fire'",
        ),
        (["layered", "--n", "120", "--lx", "5"], "lx must be at least"),
        (["sweep", "--sigma", "0.1:0.2", "--n", "100"], "start:stop:count"),
        (["rest-angle", "--n", "120", "--lx", "14", "--step", "0"], "step must be in"),
        (["critical-stress", "--n", "100", "--sigma-step", "1"], "sigma_step must be in"),
    ],
)
def test_bad_values_exit_2_naming_the_parameter(args, message, tmp_path, capsys):
    out = ["--out", str(tmp_path / "x.h5"), "--quiet"] if args[0] in SUBCOMMANDS[:3] else []
    assert main([*args, *out]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists()


def test_the_layered_scene_offers_no_slow_shift_solver(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["layered", "--n", "120", "--solver", "slow-shift", "--out", str(tmp_path / "x.h5")])
    assert e.value.code == 2
    assert "invalid choice: 'slow-shift'" in capsys.readouterr().err


def test_plot_refuses_a_zero_scale_and_a_cycle_out_of_range(tmp_path, layered_kwargs, capsys):
    path = tmp_path / "slope.h5"
    runner.run(out=path, **dict(layered_kwargs, cycles=2))
    png = str(tmp_path / "x.png")
    assert main(["plot", str(path), "--out", png, "--scale", "0"]) == 2
    assert "scale must be" in capsys.readouterr().err
    for cycle in ("0", "3"):
        assert main(["plot", str(path), "--out", png, "--cycle", cycle]) == 2
        assert "cycle must be an integer in [1, 2]" in capsys.readouterr().err
    assert main(["plot", str(path), "--out", png, "--cycle", "2"]) == 0


def test_pathwise_failure_is_a_message_and_exit_1(capsys):
    """Too few FIRE steps per increment: the estimator refuses to differentiate a truncated
    relaxation; the command says so (exit status 1), no traceback."""
    args = ["sensitivity", "--estimator", "pathwise", "--n", "100", "--seed", "3"]
    args += ["--increments", "1", "--cycles", "1", "--steps", "20", "--sigma", "0.003"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "failed: pathwise: increment" in err and "raise steps" in err
    assert "Traceback" not in err


def test_rest_angle_that_never_flows_says_so(capsys):
    args = ["rest-angle", "--n", "120", "--lx", "14", "--seed", "1", "--step", "0.02"]
    assert main([*args, "--max-ratio", "0.04"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last == "gx_over_gy >= 0.04 (the slope never flowed up to that ratio)"


def test_a_conflicting_device_count_is_refused(monkeypatch, capsys):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=3")
    assert main(["sweep", "--cpu-devices", "2", "--out", "x.h5"]) == 2
    assert "cpu_devices = 2 conflicts with XLA_FLAGS" in capsys.readouterr().err


@pytest.mark.parametrize(
    "module, command",
    [
        ("jaxcreep.scenes.homogeneous_commands", "critical-stress"),
        ("jaxcreep.scenes.layered_commands", "rest-angle"),
    ],
)
def test_measurement_commands_run_in_float64_in_a_fresh_process(module, command):
    """A measurement command's run sees float64 in a process that never enabled it (the
    tests enable x64 themselves, so only a fresh interpreter shows the command's own
    setting): the command's run is replaced by one that prints the default float dtype and
    the parsed --n, and ``main`` is called as the console script calls it."""
    import subprocess
    import sys

    code = (
        "import importlib, jax, jaxcreep.cli as cli\n"
        f"m = importlib.import_module({module!r})\n"
        f"c = m.COMMANDS[{command!r}]\n"
        "probe = lambda a: print(jax.numpy.asarray(1.0).dtype, a.n)\n"
        f"m.COMMANDS[{command!r}] = c._replace(run=probe)\n"
        f"cli.main([{command!r}, '--n', '64'])\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["float64", "64"]


@pytest.mark.parametrize("scene", ["homogeneous", "layered"])
def test_the_cached_parser_is_the_built_one(scene):
    """The parser made from a cached spec (read without the scenes, so without JAX) prints
    the same help for every command and reads a command line to the same values."""
    from jaxcreep import cli

    built = build_parser(scene)
    cached = cli._parser_of(cli._spec_of(built))
    assert cached.format_help() == built.format_help()

    def commands(p):
        return next(a for a in p._actions if a.dest == "command").choices

    assert list(commands(cached)) == list(commands(built))
    for name, sub in commands(built).items():
        assert commands(cached)[name].format_help() == sub.format_help(), name
    line = [scene, "--out", "x.h5", "--cycles", "3", "--seed", "2", "--quiet"]
    a, b = vars(cached.parse_args(line)), vars(built.parse_args(line))
    assert a == {k: v for k, v in b.items() if k not in ("func", "solver_options")}


def test_help_and_a_mistyped_option_start_no_jax(tmp_path, monkeypatch):
    """With the parsers cached (as any earlier command leaves them), ``--help`` and a
    mistyped option answer without importing JAX; the typo is named with the nearest
    option and the command's own usage. A process with a solver registered outside the
    package (this session's test solver) writes no cache."""
    import os
    import subprocess
    import sys

    from jaxcreep import cli, solver

    env = dict(os.environ, JAXCREEP_CACHE=str(tmp_path))
    monkeypatch.setenv("JAXCREEP_CACHE", str(tmp_path))
    cli._cache_parsers(build_parser(), "homogeneous")
    assert len(list(tmp_path.glob("cli-*.json"))) == (0 if "scaled-fire" in solver.SOLVERS else 2)
    own = {k: v for k, v in solver.SOLVERS.items() if v.__module__.startswith("jaxcreep.")}
    monkeypatch.setattr(solver, "SOLVERS", own)
    cli._cache_parsers(build_parser(), "homogeneous")
    assert len(list(tmp_path.glob("cli-*.json"))) == 2
    code = (
        "import sys, jaxcreep.cli as cli\n"
        "try:\n    cli.main(sys.argv[1:])\n"
        "except SystemExit as e:\n    print('exit', e.code, 'jax' in sys.modules)\n"
    )
    for argv, status in (
        (["--help"], 0),
        (["sweep", "--scene", "layered", "--help"], 0),
        (["homogeneous", "--sigmaa", "0.1", "--out", "x.h5"], 2),
    ):
        res = subprocess.run(
            [sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env
        )
        assert res.stdout.split()[-3:] == ["exit", str(status), "False"], res.stdout + res.stderr
    assert "usage: jaxcreep homogeneous" in res.stderr
    assert "--sigmaa (did you mean --sigma?)" in res.stderr


def test_a_stress_above_yield_says_how_to_find_sigma_c(tmp_path, capsys):
    """A run loaded above its yield stress flows: exit status 1, the reason, and the command
    that measures sigma_c for that N and seed."""
    args = ["homogeneous", "--n", "100", "--seed", "3", "--sigma", "0.5", "--cycles", "1"]
    assert main([*args, "--increments", "2", "--out", str(tmp_path / "x.h5"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "flowing" in err and "`jaxcreep critical-stress --n 100 --seed 3`" in err
