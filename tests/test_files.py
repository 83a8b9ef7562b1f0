"""Files at the edges: damaged, locked, of another format, a leftover temporary, a write that
fails mid-run, the kernels a run was written with. Nothing lost, nothing silent."""

import errno
import warnings

import h5py
import numpy as np
import pytest
from conftest import requires_native

from jaxcreep import io, native, runner
from jaxcreep.cli import main

# Two cycles, one checkpoint per cycle: the loading's write, then cycles 1 and 2.
KW = dict(sigma=0.004, delta=0.08, cycles=2, seed=3, chunk=1, transient=0, progress=False)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, run_kwargs):
    """An uninterrupted run of KW and its file's bytes."""
    path = tmp_path_factory.mktemp("files") / "ref.h5"
    runner.run(run_kwargs["scene"], path, **KW)
    return path, io.read(path)


def test_damaged_file_is_named_so(tmp_path, reference, run_kwargs, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(reference[0].read_bytes()[:3000])  # truncated mid-write
    with pytest.raises(io.FileProblem, match="is damaged"):
        runner.run(run_kwargs["scene"], bad, **KW)
    args = ["homogeneous", "--n", "100", "--increments", "6", "--sigma", "0.004", "--delta"]
    args += ["0.08", "--cycles", "2", "--seed", "3", "--chunk", "1", "--transient", "0"]
    assert main([*args, "--out", str(bad), "--quiet"]) == 2
    assert "is damaged" in capsys.readouterr().err
    with pytest.raises(io.FileProblem, match="does not exist"):
        io.read(tmp_path / "none.h5")


def test_missing_dataset_is_a_damaged_file_not_a_key_error(tmp_path, reference, run_kwargs):
    path = tmp_path / "holed.h5"
    path.write_bytes(reference[0].read_bytes())
    with h5py.File(path, "a") as f:
        del f["state/s"]
    with pytest.raises(io.FileProblem, match="is damaged: it lacks state/s"):
        runner.run(run_kwargs["scene"], path, **KW)


def test_other_file_format_is_refused(tmp_path, reference, run_kwargs):
    path = tmp_path / "old.h5"
    path.write_bytes(reference[0].read_bytes())
    with h5py.File(path, "a") as f:
        f.attrs[io.FORMAT_KEY] = 1
    with pytest.raises(io.FileProblem, match="in file format 1; this jaxcreep .* reads format 2"):
        runner.run(run_kwargs["scene"], path, **KW)


def test_a_second_run_on_a_locked_file_is_refused(tmp_path, run_kwargs):
    path = tmp_path / "busy.h5"
    with io.exclusive(path):
        with pytest.raises(io.FileProblem, match="is being written by another run"):
            runner.run(run_kwargs["scene"], path, **KW)
    assert not path.exists() and not path.with_name("busy.h5.lock").exists()


def test_leftover_temporary_is_removed_with_a_warning(tmp_path, reference, run_kwargs):
    path = tmp_path / "run.h5"
    left = tmp_path / "run.h5.tmp.12345"
    left.write_bytes(b"half a checkpoint")
    with pytest.warns(UserWarning, match="removed run.h5.tmp.12345"):
        runner.run(run_kwargs["scene"], path, **KW)
    assert not left.exists()
    np.testing.assert_array_equal(
        io.read(path)[1]["cycles/strain"], reference[1][1]["cycles/strain"]
    )


def test_failed_write_keeps_the_last_checkpoint_and_resumes_identically(
    tmp_path, reference, run_kwargs, monkeypatch
):
    """The disk fills during the third write (cycle 2): the run stops with WriteFailed, the
    file on disk is the second checkpoint bit for bit, no temporary is left, and the same
    call resumes to the uninterrupted run's file contents."""
    path = tmp_path / "full.h5"
    real, writes, copies = h5py.Group.create_dataset, [], []
    real_write = io.write_atomic

    def counting(*a, **k):
        writes.append(1)
        real_write(*a, **k)
        copies.append(path.read_bytes())

    def filling(self, name, *a, **k):
        if len(writes) == 3 and name.startswith("state/"):  # the third write, half done
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, name, *a, **k)

    monkeypatch.setattr(io, "write_atomic", counting)
    monkeypatch.setattr(h5py.Group, "create_dataset", filling)
    with pytest.raises(io.WriteFailed, match=r"No space left on device.*1 cycles done"):
        runner.run(run_kwargs["scene"], path, **KW)
    assert path.read_bytes() == copies[-1] and len(copies) == 2
    assert list(tmp_path.glob("full.h5.tmp*")) == []
    monkeypatch.setattr(h5py.Group, "create_dataset", real)
    runner.run(run_kwargs["scene"], path, **KW)
    attrs, data = io.read(path)
    ref_attrs, ref = reference[1]
    assert attrs["completed_cycles"] == 2 and set(data) == set(ref)
    for k in ref:
        np.testing.assert_array_equal(data[k], ref[k])


@requires_native
def test_other_kernel_sources_resume_with_a_warning(tmp_path, reference, run_kwargs):
    """A file records the compiled kernels' sources; a resume built from others (another
    jaxcreep) goes on, warns that it is not bit for bit, and records the change."""
    attrs, _ = reference[1]
    assert attrs["kernel_sources"] == native.sources_digest()
    path = tmp_path / "s.h5"
    with h5py.File(reference[0], "r") as src, h5py.File(path, "w") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        dst.attrs["completed_cycles"] = 1
        dst.attrs["kernel_sources"] = "0" * 12
        for name in ("cycles", "points", "state", "packing", "summary", "neighbors"):
            src.copy(name, dst)
    with pytest.warns(UserWarning, match="other compiled kernels .* not bit for bit"):
        runner.run(run_kwargs["scene"], path, **KW)
    attrs, _ = io.read(path)
    now = native.sources_digest()
    assert attrs["kernel_sources"] == now and attrs["completed_cycles"] == 2
    assert attrs["kernel_changes"] == f"cycle 1: native sources {'0' * 12} -> {now}; "


@requires_native
def test_the_kernel_is_recorded_and_a_change_is_refused(
    tmp_path, reference, run_kwargs, monkeypatch
):
    """A file says which kernels wrote it; resuming with the others (here JAXCREEP_NATIVE=0)
    is refused unless allowed, and then the change is recorded."""
    attrs, _ = reference[1]
    assert attrs["kernel"] == "native"
    path = tmp_path / "k.h5"
    with h5py.File(reference[0], "r") as src, h5py.File(path, "w") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        dst.attrs["completed_cycles"] = 1  # pretend the run stopped after cycle 1
        for name in ("cycles", "points", "state", "packing", "summary", "neighbors"):
            src.copy(name, dst)
    monkeypatch.setenv("JAXCREEP_NATIVE", "0")
    with pytest.raises(ValueError, match="was run with the native kernels .* the xla ones"):
        runner.run(run_kwargs["scene"], path, **KW)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # jax-md's own list (the fallback)
        runner.run(run_kwargs["scene"], path, allow_kernel_change=True, **KW)
    attrs, data = io.read(path)
    assert attrs["kernel"] == "xla" and attrs["kernel_changes"] == "cycle 1: native -> xla; "
    assert attrs["completed_cycles"] == 2 and np.all(data["cycles/status"] == 0)


def test_a_file_from_before_an_attribute_existed_still_matches(tmp_path):
    """A layered file written before the weight convention could be chosen has no ``weight``
    attribute: it was pi R_i^2, and a run asking that still matches it; r2 does not."""
    from jaxcreep import io

    attrs = dict(scene="layered", kind="run", n=120)
    io.write_atomic(tmp_path / "old.h5", attrs, {"x": np.zeros(2)})
    io.check_compatible(tmp_path / "old.h5", dict(attrs, weight="pi_r2"))
    with pytest.raises(ValueError, match="weight: file has 'pi_r2', asked 'r2'"):
        io.check_compatible(tmp_path / "old.h5", dict(attrs, weight="r2"))
