"""Sweeps: batched points equal single runs, per-point status, one compile, overflow,
resume after SIGKILL, sharding over two devices and two processes."""

import os
import signal
import socket
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from jaxcreep import batch, io, runner, sweep
from jaxcreep.scenes.homogeneous import Homogeneous
from jaxcreep.scenes.layered import Layered
from jaxcreep.scenes.layered import Setup as SlopeSetup
from jaxcreep.status import Status

SCENE = Homogeneous(n=100, increments=6)
# Seed 4 first: its list is the template the points share, and seed 3's points must
# still be seed 3's own runs (each point lists its pairs with its own radii).
GRID = dict(sigma=[0.004, 0.006, 0.03], delta=[0.0, 0.08], seeds=[4, 3])
RUN = dict(cycles=3, chunk=2, transient=1, progress=False)
# The grid the command-line tests run (two points, one chunk per cycle).
CLI = [
    "sweep", "--n", "100", "--sigma", "0.004,0.006", "--delta", "0.08", "--seeds", "1",
    "--cycles", "3", "--chunk", "1", "--transient", "1", "--increments", "6", "--quiet",
    "--cpu-devices", "1",
]  # fmt: skip
SLOPE = Layered(n=120, increments=6)
SLOPE_SETUP = SlopeSetup(lx=14.0, yb=10.0, bin_width=10.0)
# g_x = 0.004 (gx/gy = 0.4) is far above the rest angle: that point flows while tilted.
SLOPE_GRID = dict(gx=[0.0005, 0.004], delta0=[0.1], y0=[30.0, 35.0], seeds=[1])
SLOPE_CLI = [
    "sweep", "--scene", "layered", "--n", "120", "--lx", "14", "--bin-width", "10",
    "--gy", "0.01", "--gx", "0.0003,0.0005", "--delta0", "0.1", "--y0", "30", "--seeds", "1",
    "--cycles", "3", "--chunk", "1", "--transient", "1", "--increments", "6", "--quiet",
    "--cpu-devices", "1",
]  # fmt: skip


@pytest.fixture(scope="session")
def grid_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweep") / "grid.h5"
    return sweep.run(SCENE, path, **GRID, **RUN)


@pytest.fixture(scope="session")
def cli_reference(tmp_path_factory):
    """The CLI grid run in this process (one device, no interruption)."""
    path = tmp_path_factory.mktemp("sweep") / "ref.h5"
    sweep.run(SCENE, path, sigma=[0.004, 0.006], delta=[0.08], seeds=1, **dict(RUN, chunk=1))
    return io.read(path)


@pytest.fixture(scope="session")
def slope_grid(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweep") / "slopes.h5"
    return sweep.run(SLOPE, path, setup=SLOPE_SETUP, **SLOPE_GRID, **RUN)


def _point(res, **values):
    g = res["grid"]
    mask = np.ones(len(g.seed), bool)
    for k, v in values.items():
        mask &= (g.seed if k == "seed" else g.params[k]) == v
    (i,) = np.flatnonzero(mask)
    return i


def test_batched_point_equals_single_run(grid_run, run_kwargs, tmp_path):
    # run_kwargs is the same point (seed 3, sigma 0.004, Delta 0.08, 3 cycles) run alone.
    single = runner.run(out=tmp_path / "one.h5", **run_kwargs)
    i = _point(grid_run, sigma=0.004, delta=0.08, seed=3)
    # Same arithmetic up to the order of vectorised reductions: a few ulp that the
    # three cycles amplify far less than 1e-10.
    strain = grid_run["cycles"]["strain"][i]
    np.testing.assert_allclose(strain, single["cycles"]["strain"], rtol=0, atol=1e-10)
    assert grid_run["status"][i] == 0 and np.isfinite(grid_run["summary"]["deps"][i])


def test_each_point_has_its_own_status(grid_run, tmp_path):
    g, status = grid_run["grid"], grid_run["status"]
    flowing = g.params["sigma"] == 0.03
    assert np.all(status[flowing] & Status.FLOWING)
    assert np.all(np.isnan(grid_run["summary"]["deps"][flowing]))
    # The flowing points did not stop the others.
    assert np.all(status[~flowing] == 0)
    assert np.all(np.isfinite(grid_run["cycles"]["strain"][~flowing]))
    # Delta = 0: no breathing, no creep, exactly.
    still = (g.params["delta"] == 0.0) & ~flowing
    assert np.all(np.diff(grid_run["cycles"]["strain"][still], axis=1) == 0.0)
    _, data = io.read(grid_run["path"])
    assert np.all(data["cycles/steps"][still][:, 1:] == 0)
    assert np.all(data["points/failed_cycle"][flowing] == 0)


def test_file_layout(grid_run):
    attrs, data = io.read(grid_run["path"])
    p = len(grid_run["grid"].seed)
    assert attrs["scene"] == "homogeneous" and attrs["kind"] == "sweep"
    assert attrs["completed_cycles"] == 3 and attrs["points"] == p
    for k in ("force_tol", "stress_tol", "dt_max", "increments", "transient", "dtype"):
        assert k in attrs
    for k in ("sigma", "delta", "seed", "status", "failed_cycle"):
        assert data[f"points/{k}"].shape == (p,)
    for k in ("deps", "deps_err"):
        assert data[f"summary/{k}"].shape == (p,)
    assert data["cycles/strain"].shape == (p, 4)
    assert data["state/s"].shape == (p, 100, 2) and data["packing/radii"].shape == (p, 100)
    np.testing.assert_array_equal(data["points/sigma"], grid_run["grid"].params["sigma"])


def test_second_grid_compiles_nothing(grid_run, tmp_path):
    before = (batch.run._cache_size(), batch.load._cache_size())
    res = sweep.run(
        SCENE, tmp_path / "other.h5", sigma=[0.001, 0.002, 0.003], delta=[0.05, 0.1],
        seeds=[5, 6], **RUN,
    )  # fmt: skip
    assert np.all(res["status"] == 0)
    assert (batch.run._cache_size(), batch.load._cache_size()) == before


def test_overflow_is_regrown_and_rerun(cli_reference, tmp_path, monkeypatch):
    real, first = runner.shared_layout, []

    def quarter(*args):
        occupancy, cells = real(*args)
        first.append(occupancy // 4)
        return first[-1], cells

    monkeypatch.setattr(runner, "shared_layout", quarter)
    res = sweep.run(
        SCENE, tmp_path / "grown.h5", sigma=[0.004, 0.006], delta=[0.08], seeds=1,
        **dict(RUN, chunk=1),
    )  # fmt: skip
    _, data = io.read(res["path"])
    assert int(data["neighbors/max_occupancy"]) == 4 * first[0]  # grown twice
    np.testing.assert_array_equal(res["cycles"]["strain"], cli_reference[1]["cycles/strain"])


def test_bad_grids_are_refused(tmp_path):
    with pytest.raises(ValueError, match="delta must be in"):
        sweep.run(SCENE, tmp_path / "x.h5", sigma=[0.004], delta=[1.5], **RUN)
    with pytest.raises(ValueError, match="sigma must be a finite"):
        sweep.run(SCENE, tmp_path / "x.h5", sigma=[float("nan")], delta=[0.05], **RUN)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \[.gx.\]"):
        sweep.run(SCENE, tmp_path / "x.h5", gx=[0.001], **RUN)
    with pytest.raises(ValueError, match="start:stop:count"):
        sweep.parse_values("0.1:0.2", "sigma")
    assert sweep.parse_values("0.1:0.3:3", "sigma") == pytest.approx([0.1, 0.2, 0.3])
    assert not (tmp_path / "x.h5").exists()


def test_layered_sweep_points_are_their_single_runs(slope_grid, layered_kwargs, tmp_path):
    """A layered sweep: each point is its single run (the tilt, then the cycles), the one
    above the rest angle flows while tilted and stops alone, and the profiles are per point
    on common bins."""
    g, status = slope_grid["grid"], slope_grid["status"]
    steep = g.params["gx"] == 0.004
    assert np.all(status[steep] & Status.FLOWING) and np.all(status[~steep] == 0)
    assert np.all(slope_grid["failed_cycle"][steep] == 0)
    # layered_kwargs is the point (seed 1, g_x 0.0005, Delta_0 0.1, y0 35) run alone.
    single = runner.run(out=tmp_path / "one.h5", **layered_kwargs)
    i = _point(slope_grid, gx=0.0005, y0=35.0, seed=1)
    for k in ("x", "y", "surface"):
        np.testing.assert_allclose(
            slope_grid["cycles"][k][i], single["cycles"][k], rtol=0, atol=1e-8
        )
    profile = slope_grid["summary"]
    keep = np.isfinite(profile["du"][i])
    np.testing.assert_allclose(profile["y"][keep], single["summary"]["y"])
    np.testing.assert_allclose(profile["du"][i][keep], single["summary"]["du"], atol=1e-8)
    assert np.all(np.isnan(profile["top_du"][steep]))


def _cli(args, env=None):
    """The command line in a subprocess, without the device count an in-process CLI test may
    have put into XLA_FLAGS (the commands choose their own)."""
    base = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    return [sys.executable, "-m", "jaxcreep.cli", *args], dict(base, **(env or {}))


def _killed_and_resumed(args, out):
    """Run the command line ``args`` into ``out``, SIGKILL it after its first checkpointed
    cycle, run the same command again to the end, and return the file."""
    cmd, env = _cli([*args, "--out", str(out)])
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    killed_at = None
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if out.exists():
            try:
                with h5py.File(out, "r") as f:
                    done = int(f.attrs["completed_cycles"])
            except OSError:
                done = -1
            if done >= 1:
                proc.send_signal(signal.SIGKILL)
                killed_at = done
                break
        time.sleep(0.05)
    proc.wait()
    assert killed_at is not None and killed_at < 3, "the run was not interrupted mid-way"
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    attrs, data = io.read(out)
    assert attrs["completed_cycles"] == 3
    return data


def test_sigkill_then_same_command_gives_identical_results(cli_reference, tmp_path):
    data = _killed_and_resumed(CLI, tmp_path / "killed.h5")
    ref = cli_reference[1]
    for k in ("strain", "stress", "energy", "steps", "status"):
        np.testing.assert_array_equal(data[f"cycles/{k}"], ref[f"cycles/{k}"])


def test_layered_sweep_sigkill_then_same_command_gives_identical_results(tmp_path):
    ref = tmp_path / "ref.h5"
    sweep.run(
        SLOPE, ref, setup=SLOPE_SETUP, gx=[0.0003, 0.0005], delta0=[0.1], y0=[30.0], seeds=1,
        **dict(RUN, chunk=1),
    )  # fmt: skip
    data = _killed_and_resumed(SLOPE_CLI, tmp_path / "killed.h5")
    _, ref = io.read(ref)
    for k in ("x", "y", "surface", "steps", "status"):
        np.testing.assert_array_equal(data[f"cycles/{k}"], ref[f"cycles/{k}"])
    np.testing.assert_array_equal(data["summary/du"], ref["summary/du"])


def _free_port():
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_devices_and_two_processes_agree(cli_reference, tmp_path):
    two = tmp_path / "two_devices.h5"
    cmd, env = _cli([*CLI, "--out", str(two), "--cpu-devices", "2"])
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    procs = tmp_path / "two_processes.h5"
    port = _free_port()
    jobs = []
    for rank in (0, 1):
        cmd, env = _cli(
            [*CLI, "--out", str(procs), "--coordinator", f"localhost:{port}"]
            + ["--num-processes", "2", "--process-id", str(rank)]
        )
        jobs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE))
    for job in jobs:
        _, err = job.communicate(timeout=600)
        assert job.returncode == 0, err.decode()[-2000:]
    a_two, d_two = io.read(two)
    _, d_procs = io.read(procs)
    ref = cli_reference[1]
    # Two processes of one device each run the very program of one process with two devices.
    for k in ("strain", "stress", "steps", "status"):
        np.testing.assert_array_equal(d_procs[f"cycles/{k}"], d_two[f"cycles/{k}"])
    # Against one device: the partitioned program may reorder reductions (a few ulp).
    np.testing.assert_allclose(d_two["cycles/strain"], ref["cycles/strain"], rtol=0, atol=1e-10)
    np.testing.assert_array_equal(d_two["points/status"], ref["points/status"])
