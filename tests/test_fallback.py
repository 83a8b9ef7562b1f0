"""The XLA path as a product: end to end without the compiled kernels, in fresh processes.

What a GPU user, a machine without a C++ compiler, or ``JAXCREEP_NATIVE=0`` runs: XLA pair
sums, jax-md's cell-list build and the XLA FIRE loop. One subprocess runs a checkpointed run
interrupted and resumed, a small sweep and a layered run with ``JAXCREEP_NATIVE=0``; another
hides the compiler and the kernel cache and checks the warning and the file's kernel.
"""

import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import sys, warnings
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import jaxcreep
    from jaxcreep import io, native, runner

    out = sys.argv[1]
    assert not native.available("float64", "int32")
    scene = jaxcreep.Homogeneous(n=100, increments=6)
    kw = dict(sigma=0.004, delta=0.08, cycles=2, seed=3, chunk=1, transient=0, progress=False)

    ref = runner.run(scene, out + "/ref.h5", **kw)
    attrs, _ = io.read(out + "/ref.h5")
    assert attrs["kernel"] == "xla", attrs["kernel"]

    real, calls = io.write_atomic, []
    def dies(*a, **k):
        real(*a, **k)
        calls.append(1)
        if len(calls) == 2:  # the loading and the first cycle written
            raise KeyboardInterrupt
    io.write_atomic = dies
    try:
        runner.run(scene, out + "/cut.h5", **kw)
    except KeyboardInterrupt:
        pass
    io.write_atomic = real
    assert io.read(out + "/cut.h5")[0]["completed_cycles"] == 1
    resumed = runner.run(scene, out + "/cut.h5", **kw)
    np.testing.assert_array_equal(resumed["cycles"]["strain"], ref["cycles"]["strain"])
    strain = ref["cycles"]["strain"]
    assert np.all(ref["cycles"]["status"] == 0) and strain[2] != strain[0]

    res = jaxcreep.run_sweep(scene, out + "/sweep.h5", sigma=[0.004, 0.03], delta=[0.08],
                             seeds=[3], cycles=2, chunk=1, progress=False)
    assert res["status"][0] == 0 and res["status"][1] & jaxcreep.Status.FLOWING
    np.testing.assert_allclose(res["cycles"]["strain"][0], ref["cycles"]["strain"], atol=1e-10)

    slope = jaxcreep.Layered(n=120, increments=6)
    from jaxcreep.scenes.layered import Setup
    lay = runner.run(slope, out + "/slope.h5", gx=0.0005, delta0=0.1, y0=35.0, cycles=2,
                     seed=1, chunk=1, transient=0, setup=Setup(lx=14.0, bin_width=10.0),
                     progress=False)
    assert np.all(lay["cycles"]["status"] == 0) and np.all(np.isfinite(lay["summary"]["du"]))
    print("fallback ok")
    """
)


def _python(args, env):
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=env, timeout=900
    )


def test_xla_path_end_to_end(tmp_path):
    """JAXCREEP_NATIVE=0: a run, an interrupted run resumed to the same strains, a sweep with
    a flowing point beside a creeping one (the creeping one equal to the single run), and a
    layered run."""
    script = tmp_path / "fallback.py"
    script.write_text(SCRIPT)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    res = _python([str(script), str(tmp_path)], dict(env, JAXCREEP_NATIVE="0"))
    assert res.returncode == 0 and "fallback ok" in res.stdout, res.stderr[-3000:]


def test_without_a_compiler(tmp_path):
    """No C++ compiler (CXX points nowhere) and an empty kernel cache: the command warns what
    it costs and runs in XLA (kernel "xla" in the file)."""
    cache = tmp_path / "cache"
    cache.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAXCREEP_NATIVE")}
    env.update(JAXCREEP_CACHE=str(cache), CXX=str(tmp_path / "no-such-compiler"))
    out = tmp_path / "run.h5"
    args = ["-m", "jaxcreep.cli", "homogeneous", "--n", "100", "--increments", "6"]
    args += ["--cycles", "1", "--transient", "0", "--seed", "3", "--quiet", "--out", str(out)]
    res = _python(args, env)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "the compiled kernels were not built or loaded" in res.stderr
    assert "slower per FIRE step" in res.stderr
    probe = f"from jaxcreep import io; print(io.read({str(out)!r})[0]['kernel'])"
    assert _python(["-c", probe], env).stdout.strip() == "xla"


def test_a_corrupt_cached_library_is_rebuilt_or_falls_back(tmp_path, monkeypatch):
    """A cached library that cannot be loaded is deleted and rebuilt; with no compiler to
    rebuild it, the kernels are off with the warning that says what it costs. (The cached
    lookup itself, unwrapped, in this process: nothing is registered when loading fails.)"""
    from jaxcreep import native

    monkeypatch.setenv("JAXCREEP_CACHE", str(tmp_path))
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    lib = native.library_path()
    lib.write_bytes(b"not a shared library")
    with pytest.warns(UserWarning) as caught:
        assert native._library.__wrapped__() is None
    text = " | ".join(str(w.message) for w in caught)
    assert "cannot be loaded" in text and "rebuilding them" in text
    assert "not built or loaded" in text and "slower per FIRE step" in text
    assert not lib.exists()  # the corrupt file is gone
