"""Saved shapes (``output.save_shape``), ``esail plot --shape`` and ``esail animate``.

The physics asserted: from the spinning equilibrium without thrust or gravity the sail
is at rest in the hub frame and turns at the spin rate in the inertial axes, the anchors
are fixed on the hub, and after a cut the two parts are drawn apart at the cut ends.
The images are read back: their size in pixels, that they are not blank, and the
animation's frame count.
"""

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from PIL import Image, ImageSequence

import esail_jax as es
from esail_jax import cli
from esail_jax._io import sail_view
from esail_jax._io.results import write_dataset
from esail_jax._io.variables import SHAPE, saved
from esail_jax._model.model import structure_from_config

REPO = Path(__file__).resolve().parents[1]

FREE = {
    "main_tether.count": 4, "main_tether.length": 1000.0, "main_tether.elements": 4, "aux_tether.elements": 2,
    "initial.state": "equilibrium", "environment.thrust": False, "environment.gravity": False,
    "output.duration": 600.0, "output.save_interval": 60.0, "output.save_shape": True, "output.progress": False,
    "solver.method": "dopri8", "solver.rtol": 1e-9, "solver.atol": 1e-9,
}
"""4 x 4 elements of 1 km with the ring, spinning freely from its equilibrium for 600 s."""

CUT = {**FREE, "aux_tether.enabled": False, "environment.thrust": True,
       "fault": [{"kind": "cut", "time": 300.0, "tether": 1, "element": 2, "fraction": 0.5}]}
"""The same sail without the ring, thrust on, tether 1 cut halfway along its element 2 at 300 s."""


@pytest.fixture(scope="module")
def free_run():
    return es.simulate(es.default_config().replace(**FREE))


@pytest.fixture(scope="module")
def cut_run():
    return es.simulate(es.default_config().replace(**CUT))


@pytest.fixture(scope="module")
def free_file(free_run, tmp_path_factory):
    path = tmp_path_factory.mktemp("shape") / "free.nc"
    write_dataset(free_run, path)
    return path


@pytest.mark.slow
def test_the_equilibrium_is_at_rest_in_the_hub_frame_and_turns_at_the_spin_rate(free_run):
    ds = free_run
    xb, x, a = ds.node_position_b.values, ds.node_position.values, ds.hub_frame.values
    # the two frames are one rotation apart: x = a xb, a orthonormal (round-off)
    np.testing.assert_allclose(np.einsum("tij,tmnj->tmni", a, xb), x, atol=1e-9 * 1000.0)
    np.testing.assert_allclose(np.einsum("tki,tkj->tij", a, a), np.broadcast_to(np.eye(3), a.shape), atol=1e-13)
    # anchors are points of the rigid hub: fixed in its frame (the hub radius is 1 m; round-off)
    np.testing.assert_allclose(xb[:, :, 0], np.broadcast_to(xb[0, :, 0], xb[:, :, 0].shape), atol=1e-12)
    # a steady spin: every node at rest in the hub frame; 1e-6 of the span covers the integration
    # error at rtol 1e-9 over 600 s (measured 3e-9)
    np.testing.assert_allclose(xb, np.broadcast_to(xb[0], xb.shape), atol=1e-6 * 1000.0)
    # in the inertial axes the remote units turn about the fixed hub axis at the spin rate
    axis = a[0, :, 0]
    np.testing.assert_allclose(a[:, :, 0], np.broadcast_to(axis, a[:, :, 0].shape), atol=1e-9)
    u = a[0, :, 1]
    v = np.cross(axis, u)
    tip = x[:, 0, -1]
    angle = np.unwrap(np.arctan2(tip @ v, tip @ u))
    t, w = ds.time.values, float(ds.spin_rate.values[0])
    np.testing.assert_allclose(angle - angle[0], w * t, rtol=0, atol=1e-6)  # rad after 2.4 rad of spin
    assert float(np.max(np.abs(ds.spin_rate.values - w))) < 1e-9 * w
    # the Sun direction is a unit vector at the sail angle from the hub axis (which, here, is the spin
    # normal), as the Sun line turns with the orbit (1.2e-4 rad in 600 s)
    sun = ds.sun_direction.values
    np.testing.assert_allclose(np.linalg.norm(sun, axis=1), 1.0, rtol=1e-14)
    cos = np.abs(np.einsum("ti,ti->t", a[:, :, 0], sun))
    np.testing.assert_allclose(np.arccos(np.minimum(cos, 1.0)), ds.sail_angle.values, atol=1e-7)
    assert ds.sail_angle.values[-1] > 1e-4


@pytest.mark.slow
def test_shapes_are_off_by_default_and_check_states_their_size(free_run, tmp_path, capsys):
    assert not es.default_config().output.save_shape
    config = tmp_path / "sail.toml"
    config.write_text("[output]\nsave_shape = true\n")
    assert cli.main(["check", str(config), "--set", "main_tether.count=4", "--set", "main_tether.elements=4",
                     "--set", "aux_tether.elements=2", "--set", "output.duration=600",
                     "--set", "output.save_interval=60"]) == 0
    line = next(s for s in capsys.readouterr().out.splitlines() if s.startswith("# output.save_shape"))
    floats, times, mb = re.search(r"(\d+) floats at each of (\d+) saved times, ([\d.]+) MB", line).groups()
    shape_vars = [v for v in free_run.data_vars if v in SHAPE]
    # what a run saves is what variables.saved says (the sweep's memory estimate counts it)
    assert set(free_run.data_vars) == set(saved(structure_from_config(es.default_config().replace(**FREE))))
    assert not SHAPE & set(saved(structure_from_config(es.default_config())))
    per_time = sum(free_run[v].isel(time=0).size for v in shape_vars)
    assert int(floats) == per_time and int(times) == free_run.sizes["time"]
    assert float(mb) == pytest.approx(8 * per_time * free_run.sizes["time"] / 1e6, rel=5e-3)


@pytest.mark.slow
def test_a_cut_is_drawn_as_two_parts_from_the_cut_ends(cut_run):
    ds = cut_run
    place = ds.cut_place.values[:, 0]
    before, after = ds.time.values < 300.0, ds.time.values > 300.0
    np.testing.assert_array_equal(place[before], np.broadcast_to([-1.0, -1.0, 0.0], place[before].shape))
    np.testing.assert_array_equal(place[after], np.broadcast_to([1.0, 2.0, 1.0], place[after].shape))
    i = int(np.argmax(after))
    main, aux = sail_view._pieces(ds, i, "hub")
    assert aux == [] and len(main) == 5  # three whole tethers, the cut one in two parts
    inner, outer = main[1], main[2]
    a, b = ds.cut_end_position_b.values[i, 0]
    np.testing.assert_array_equal(inner[-1], a)
    np.testing.assert_array_equal(outer[0], b)
    nodes = ds.node_position_b.values[i, 1]
    np.testing.assert_array_equal(inner[:-1], nodes[:3])
    np.testing.assert_array_equal(outer[1:], nodes[3:])
    # the cut ends part: at the cut the pieces' ends coincide, later they separate
    gap = np.linalg.norm(ds.cut_end_position_b.values[:, 0, 0] - ds.cut_end_position_b.values[:, 0, 1], axis=1)
    assert gap[-1] > 1.0 and gap[-1] > 10 * gap[i]


def test_deflection_is_multiplied_by_the_factor_and_the_factor_is_a_1_2_5_number():
    # a chord along y with a known bow along z: the drawn bow is the factor times the true one
    s = np.linspace(0.0, 1.0, 5)
    line = np.stack([0.0 * s, 1000.0 * s, 2.0 * np.sin(np.pi * s)], axis=1)
    bow = sail_view._bow(line)
    np.testing.assert_allclose(bow[:, 2], line[:, 2], atol=1e-12)
    np.testing.assert_allclose(bow[:, :2], 0.0, atol=1e-12)
    ds = xr.Dataset({"node_position_b": (("time", "tether", "node", "axis"), line[None, None]),
                     "node_position": (("time", "tether", "node", "axis_inertial"), line[None, None])},
                    coords={"time": [0.0]})
    factor = sail_view.deflection_factor(ds)
    assert factor == 50.0  # 0.1 x 1000 m / 2 m = 50, a 1-2-5 number
    ds2 = ds.assign(node_position_b=ds.node_position_b * [1.0, 1.0, 0.15])  # a bow of 0.3 m: 333 -> 200
    assert sail_view.deflection_factor(ds2) == 200.0
    assert sail_view._frame_indices(901, 120)[-1] == 900 and len(sail_view._frame_indices(901, 120)) == 120
    assert sail_view._frame_indices(11, 120) == list(range(11))


def _not_blank(image):
    pixels = np.asarray(image.convert("L"), float)
    return pixels.std() > 5.0 and (pixels < 128).mean() > 0.005  # some dark ink on the white page


@pytest.mark.slow
def test_plot_shape_writes_both_frames_at_the_chosen_times(free_file, tmp_path, capsys):
    out = tmp_path / "figs"
    assert cli.main(["plot", str(free_file), "--shape", "--at", "0,300", "-o", str(out), "--dpi", "50"]) == 0
    written = capsys.readouterr().out.split()
    assert sorted(p.rsplit("/", 1)[-1] for p in written) == [
        "shape_hub_0s.png", "shape_hub_300s.png", "shape_inertial_0s.png", "shape_inertial_300s.png"]
    for path in written:
        with Image.open(path) as image:
            assert image.format == "PNG" and image.size == (600, 280)  # 12 x 5.6 in at 50 dpi
            assert _not_blank(image)
    assert not list(out.glob(".*.tmp*"))


@pytest.mark.slow
def test_animate_writes_a_gif_with_one_frame_per_saved_time(free_file, tmp_path, capsys):
    out = tmp_path / "sail.gif"
    assert cli.main(["animate", str(free_file), "-o", str(out), "--dpi", "40", "--frames", "6"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.size == (256, 256)  # 6.4 x 6.4 in at 40 dpi
        frames = [frame.copy() for frame in ImageSequence.Iterator(gif)]
    assert len(frames) == 6
    assert all(_not_blank(f) for f in frames)
    # each frame has its own time stamp: no two frames are the same picture
    arrays = [np.asarray(f.convert("L"), float) for f in frames]
    assert min(np.abs(p - q).sum() for p, q in zip(arrays, arrays[1:])) > 0


@pytest.mark.slow
def test_animate_writes_an_mp4_through_ffmpeg(free_file, tmp_path):
    if sail_view._ffmpeg() is None:
        pytest.skip("no ffmpeg (imageio-ffmpeg is in the test extras)")
    out = tmp_path / "sail.mp4"
    assert cli.main(["animate", str(free_file), "-o", str(out), "--dpi", "40", "--frames", "4"]) == 0
    head = out.read_bytes()[:12]
    assert head[4:8] == b"ftyp" and out.stat().st_size > 1000


@pytest.mark.slow
def test_bad_requests_get_clear_errors(free_file, tmp_path, capsys, monkeypatch):
    plain = tmp_path / "plain.nc"
    ds = xr.open_dataset(free_file).load()
    write_dataset(ds.drop_vars([v for v in ds.data_vars if "position" in v or v in ("hub_frame", "sun_direction")]),
                  plain)
    cases = [
        (["plot", str(plain), "--shape"], "output.save_shape = true"),
        (["animate", str(plain), "-o", str(tmp_path / "a.gif")], "output.save_shape = true"),
        (["animate", str(free_file), "-o", str(tmp_path / "a.avi")], "must end in .gif or .mp4"),
        (["plot", str(free_file), "--shape", "--at", "soon"], "--at = 'soon'"),
        (["plot", str(free_file), "--shape", "--exaggerate", "-2"], "--exaggerate = -2.0"),
        (["plot", str(free_file), "--at", "60"], "--at goes with --shape"),
        (["animate", str(free_file), "--frames", "0"], "--frames = 0"),
    ]
    for argv, message in cases:
        assert cli.main(argv) == 2, argv
        assert message in capsys.readouterr().err, argv
    monkeypatch.setattr(sail_view, "_ffmpeg", lambda: None)
    assert cli.main(["animate", str(free_file), "-o", str(tmp_path / "a.mp4")]) == 2
    assert "MP4 needs ffmpeg" in capsys.readouterr().err
    assert not list(tmp_path.glob("a.*"))


@pytest.mark.slow
def test_the_readme_commands_draw_and_animate_the_papers_sail(tmp_path):
    """README's two commands, as written (the example file from the repository): the paper's sail at
    30 deg for an hour, its shape at 0 and 3600 s in both frames, and a GIF of its 61 saved times."""
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    block = next(b for b in re.findall(r"```bash\n(.*?)```", readme, flags=re.S) if "esail animate" in b)
    commands = [line for line in block.splitlines() if line.strip()]
    assert len(commands) == 2
    for command in commands:
        done = subprocess.run(command.replace("examples/", f"{REPO}/examples/"), shell=True, cwd=tmp_path,
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr
    names = sorted(p.name for p in (tmp_path / "sail30_figures").iterdir())
    assert names == ["shape_hub_0s.png", "shape_hub_3600s.png", "shape_inertial_0s.png", "shape_inertial_3600s.png"]
    for name in names:
        with Image.open(tmp_path / "sail30_figures" / name) as image:
            assert image.size == (1440, 672) and _not_blank(image)  # 12 x 5.6 in at 120 dpi
    with Image.open(tmp_path / "sail30.gif") as gif:
        assert gif.size == (576, 576)  # 6.4 in at 90 dpi
        frames = [frame.copy() for frame in ImageSequence.Iterator(gif)]
    assert len(frames) == 61 and all(_not_blank(f) for f in frames)
