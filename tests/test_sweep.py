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

from jaxcreep import io, runner, sweep
from jaxcreep.scenes import homogeneous as hom
from jaxcreep.status import Status

CONFIG = hom.HomogeneousConfig(n=100, increments=6)
# Seed 4 first: its list is the template the points share, and seed 3's points must
# still be seed 3's own runs (each point lists its pairs with its own radii).
GRID = dict(sigma=[0.004, 0.006, 0.03], delta=[0.0, 0.08], seeds=[4, 3])
RUN = dict(n=100, cycles=3, chunk=2, transient=1, config=CONFIG, progress=False)
# The grid the command-line tests run (two points, one chunk per cycle).
CLI = [
    "sweep", "--n", "100", "--sigma", "0.004,0.006", "--delta", "0.08", "--seeds", "1",
    "--cycles", "3", "--chunk", "1", "--transient", "1", "--increments", "6", "--quiet",
    "--cpu-devices", "1",
]  # fmt: skip


@pytest.fixture(scope="session")
def grid_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweep") / "grid.h5"
    return sweep.run(path, **GRID, **RUN)


@pytest.fixture(scope="session")
def cli_reference(tmp_path_factory):
    """The CLI grid run in this process (one device, no interruption)."""
    path = tmp_path_factory.mktemp("sweep") / "ref.h5"
    sweep.run(path, sigma=[0.004, 0.006], delta=[0.08], seeds=1, **dict(RUN, chunk=1))
    return io.read(path)


def _point(res, sigma, delta, seed=3):
    g = res["grid"]
    (i,) = np.flatnonzero((g.sigma == sigma) & (g.delta == delta) & (g.seed == seed))
    return i


def test_batched_point_equals_single_run(grid_run, run_kwargs, tmp_path):
    # run_kwargs is the same point (seed 3, sigma 0.004, Delta 0.08, 3 cycles) run alone.
    single = runner.homogeneous(tmp_path / "one.h5", **run_kwargs)
    i = _point(grid_run, 0.004, 0.08)
    # Same arithmetic up to the order of vectorised reductions: a few ulp that the
    # three cycles amplify far less than 1e-10.
    np.testing.assert_allclose(grid_run["strain"][i], single["strain"], rtol=0, atol=1e-10)
    assert grid_run["status"][i] == 0 and np.isfinite(grid_run["deps"][i])


def test_each_point_has_its_own_status(grid_run, tmp_path):
    g, status = grid_run["grid"], grid_run["status"]
    flowing = g.sigma == 0.03
    assert np.all(status[flowing] & Status.FLOWING)
    assert np.all(np.isnan(grid_run["deps"][flowing]))
    # The flowing points did not stop the others.
    assert np.all(status[~flowing] == 0)
    assert np.all(np.isfinite(grid_run["strain"][~flowing]))
    # Delta = 0: no breathing, no creep, exactly.
    still = (g.delta == 0.0) & ~flowing
    assert np.all(np.diff(grid_run["strain"][still], axis=1) == 0.0)
    _, data = io.read(grid_run["path"])
    assert np.all(data["grid/steps"][still][:, 1:] == 0)
    assert np.all(data["grid/failed_cycle"][flowing] == 0)


def test_file_layout(grid_run):
    attrs, data = io.read(grid_run["path"])
    p = len(grid_run["grid"].sigma)
    assert attrs["scene"] == "sweep" and attrs["completed_cycles"] == 3 and attrs["points"] == p
    for k in ("force_tol", "stress_tol", "dt_max", "increments", "transient", "dtype"):
        assert k in attrs
    for k in ("sigma", "delta", "seed", "deps", "deps_err", "status"):
        assert data[f"grid/{k}"].shape == (p,)
    assert data["grid/strain"].shape == (p, 4)
    np.testing.assert_array_equal(data["grid/sigma"], grid_run["grid"].sigma)


def test_second_grid_compiles_nothing(grid_run, tmp_path):
    before = (sweep.run_batch._cache_size(), sweep.relax_batch._cache_size())
    res = sweep.run(
        tmp_path / "other.h5", sigma=[0.001, 0.002, 0.003], delta=[0.05, 0.1], seeds=[5, 6], **RUN
    )
    assert np.all(res["status"] == 0)
    assert (sweep.run_batch._cache_size(), sweep.relax_batch._cache_size()) == before


def test_overflow_is_regrown_and_rerun(cli_reference, tmp_path, monkeypatch):
    real, first = sweep._shared_layout, []

    def quarter(*args):
        occupancy, cells = real(*args)
        first.append(occupancy // 4)
        return first[-1], cells

    monkeypatch.setattr(sweep, "_shared_layout", quarter)
    res = sweep.run(
        tmp_path / "grown.h5", sigma=[0.004, 0.006], delta=[0.08], seeds=1, **dict(RUN, chunk=1)
    )
    _, data = io.read(res["path"])
    assert int(data["neighbors/max_occupancy"]) == 4 * first[0]  # grown twice
    np.testing.assert_array_equal(res["strain"], cli_reference[1]["grid/strain"])


def test_bad_grids_are_refused(tmp_path):
    with pytest.raises(ValueError, match="delta must be in"):
        sweep.run(tmp_path / "x.h5", sigma=[0.004], delta=[1.5], **RUN)
    with pytest.raises(ValueError, match="sigma must be a finite"):
        sweep.run(tmp_path / "x.h5", sigma=[float("nan")], delta=[0.05], **RUN)
    with pytest.raises(ValueError, match="start:stop:count"):
        sweep.parse_values("0.1:0.2", "sigma")
    assert sweep.parse_values("0.1:0.3:3", "sigma") == pytest.approx([0.1, 0.2, 0.3])
    assert not (tmp_path / "x.h5").exists()


def _cli(args, env=None):
    return [sys.executable, "-m", "jaxcreep.cli", *args], dict(os.environ, **(env or {}))


def test_sigkill_then_same_command_gives_identical_results(cli_reference, tmp_path):
    out = tmp_path / "killed.h5"
    cmd, env = _cli([*CLI, "--out", str(out)])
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
    ref = cli_reference[1]
    for k in ("strain", "stress", "energy", "steps", "status"):
        np.testing.assert_array_equal(data[f"grid/{k}"], ref[f"grid/{k}"])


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
        np.testing.assert_array_equal(d_procs[f"grid/{k}"], d_two[f"grid/{k}"])
    # Against one device: the partitioned program may reorder reductions (a few ulp).
    np.testing.assert_allclose(d_two["grid/strain"], ref["grid/strain"], rtol=0, atol=1e-10)
    np.testing.assert_array_equal(d_two["grid/status"], ref["grid/status"])
