"""Configurations out to LAMMPS and extended XYZ: the files are read back with plain parsers
written here (not the writers' code) and compared with the run file's own datasets."""

import numpy as np
import pytest

from jaxcreep import io, runner
from jaxcreep.cli import main
from jaxcreep.export import export
from jaxcreep.scene import views_of
from jaxcreep.scenes import from_attrs


@pytest.fixture(scope="module")
def runs(tmp_path_factory, run_kwargs, layered_kwargs):
    """A two-cycle run file of each scene: {scene name: path}."""
    folder = tmp_path_factory.mktemp("export")
    paths = dict(homogeneous=folder / "box.h5", layered=folder / "slope.h5")
    runner.run(out=paths["homogeneous"], **dict(run_kwargs, cycles=2))
    runner.run(out=paths["layered"], **dict(layered_kwargs, cycles=2))
    return paths


def read_lammps_data(path):
    """Box (lx, ly, xy) and the Atoms rows (id, type, diameter, density, x, y, z)."""
    lines = path.read_text().splitlines()
    head = {}
    for line in lines:
        words = line.split()
        if line.endswith("xlo xhi"):
            head["x"] = [float(w) for w in words[:2]]
        elif line.endswith("ylo yhi"):
            head["y"] = [float(w) for w in words[:2]]
        elif line.endswith("xy xz yz"):
            head["xy"] = float(words[0])
        elif line.endswith(" atoms"):
            head["n"] = int(words[0])
    start = next(k for k, line in enumerate(lines) if line.startswith("Atoms")) + 2
    rows = np.array([[float(w) for w in line.split()] for line in lines[start:] if line])
    return head, rows


def stored(attrs, data, cycle):
    """The run file's own positions, radii and box side lengths at ``cycle`` (None: state)."""
    radii, (lx, ly) = data["packing/radii"], data["packing/lengths"]
    if attrs["scene"] == "homogeneous":
        if cycle is None:
            return data["state/positions"], float(data["state/shift"]), radii, lx, ly
        return data["cycles/positions"][cycle], float(data["cycles/shift"][cycle]), radii, lx, ly
    if cycle is None:
        return data["state/positions"], 0.0, radii, lx, ly
    r = np.stack([data["cycles/x"][cycle], data["cycles/y"][cycle]], axis=1)
    return r, 0.0, radii, lx, ly


def same_point_modulo_box(a, b, lx, ly, shift):
    """True where a - b is a lattice vector of the box [[lx, shift], [0, ly]]."""
    d = a - b
    m = np.round(d[:, 1] / ly)
    dx = d[:, 0] - m * shift
    return np.all(np.abs(d[:, 1] - m * ly) < 1e-9) and np.all(
        np.abs(dx - np.round(dx / lx) * lx) < 1e-9
    )


@pytest.mark.parametrize("scene", ["homogeneous", "layered"])
@pytest.mark.parametrize("cycle", [None, 0, 2])
def test_lammps_data_holds_the_run_file_configuration(runs, scene, cycle, tmp_path):
    path = runs[scene]
    out = tmp_path / "frame.data"
    export(path, out, "lammps-data", cycle)
    head, rows = read_lammps_data(out)
    attrs, data = io.read(path)
    r, shift, radii, lx, ly = stored(attrs, data, cycle)
    n = len(radii)
    assert head["n"] == n == len(rows)
    assert head["x"] == [0.0, lx] and head["y"] == [0.0, ly] and head["xy"] == shift
    assert abs(shift) <= lx / 2  # LAMMPS refuses a tilt beyond half the box
    np.testing.assert_array_equal(rows[:, 0], np.arange(1, n + 1))
    np.testing.assert_array_equal(rows[:, 2], 2 * radii)
    np.testing.assert_allclose(rows[:, 3] * np.pi * radii**2, 1.0, rtol=1e-15)  # unit masses
    xy = rows[:, 4:6]
    # inside the triclinic box: fractional coordinates in [0, 1)
    frac_y = xy[:, 1] / ly
    frac_x = (xy[:, 0] - frac_y * shift) / lx
    assert np.all((frac_x >= 0) & (frac_x < 1) & (frac_y >= 0) & (frac_y < 1 + 1e-12))
    assert same_point_modulo_box(xy, r, lx, ly, shift)


def test_last_checkpoint_is_the_end_of_the_last_cycle(runs, tmp_path):
    for path in runs.values():
        attrs, data = io.read(path)
        views = views_of(type(from_attrs(attrs)))
        a = views.frame(attrs, data)
        b = views.frame(attrs, data, int(attrs["completed_cycles"]))
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(a[2], b[2])


def test_extxyz_lattice_and_rows(runs, tmp_path):
    out = tmp_path / "frame.xyz"
    export(runs["homogeneous"], out, "extxyz", 1)
    lines = out.read_text().splitlines()
    attrs, data = io.read(runs["homogeneous"])
    r, shift, radii, lx, ly = stored(attrs, data, 1)
    assert int(lines[0]) == len(radii) == len(lines) - 2
    lattice = np.array(lines[1].split('Lattice="')[1].split('"')[0].split(), float)
    np.testing.assert_array_equal(lattice.reshape(3, 3)[:2, :2], [[lx, 0.0], [shift, ly]])
    assert "Properties=species:S:1:pos:R:3:radius:R:1" in lines[1]
    rows = np.array([line.split()[1:] for line in lines[2:]], float)
    np.testing.assert_array_equal(rows[:, 3], radii)
    assert same_point_modulo_box(rows[:, :2], r, lx, ly, shift)


def test_export_command_exit_codes(runs, tmp_path, capsys):
    out = str(tmp_path / "x.data")
    path = str(runs["layered"])
    assert main(["export", path, "--format", "lammps-data", "--out", out]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert main(["export", path, "--format", "extxyz", "--cycle", "3", "--out", out]) == 2
    assert "cycle must be an integer in [0, 2]" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "none.h5"), "--format", "extxyz", "--out", out]) == 2


@pytest.mark.parametrize("cycle", [None, 1])
@pytest.mark.parametrize("scene", ["homogeneous", "layered"])
def test_a_sweep_file_is_refused(monkeypatch, tmp_path, scene, cycle):
    """A sweep file's root attribute ``kind`` says so (and ``points`` counts its points)."""
    from jaxcreep.export import export

    attrs = dict(scene=scene, kind="sweep", points=4, completed_cycles=2)
    monkeypatch.setattr(io, "read", lambda path: (attrs, {}))
    with pytest.raises(ValueError, match="sweep file"):
        export(tmp_path / "sweep.h5", tmp_path / "x.xyz", cycle=cycle)
