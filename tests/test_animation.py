"""animation.gif (supercav.animation.animate): a valid multi-frame GIF whose frames move, with
the transom contact shown in the frames where the exact contact model says the tail touches."""

import math

import numpy as np
import pytest
from PIL import Image

from supercav import animation
from supercav.manoeuvres.dive import DiveBounds, DiveConfig, solve_dive
from supercav.manoeuvres.snapshot import transom_immersion

# slow: the quick loop (-m 'not slow') stays near a minute; CI runs every test
pytestmark = pytest.mark.slow


def _frames(path):
    with Image.open(path) as im:
        assert im.format == "GIF"
        out, durations = [], []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info.get("duration"))
            out.append(np.asarray(im.convert("RGB"), dtype=int))
    return out, durations


def test_animation_of_a_dive_is_a_gif_whose_frames_move(tmp_path, reduced_dive):
    res = reduced_dive  # solve_dive(DiveConfig(nodes=(4, 6))) of this run (tests/conftest.py)
    path = animation.animate(res, tmp_path / animation.ANIMATION, frames=6, fps=5)
    assert path.read_bytes()[:6] == b"GIF89a"
    frames, durations = _frames(path)
    assert len(frames) == 6
    assert all(d == 200 for d in durations)  # 1000 ms / 5 fps
    for a, b in zip(frames[:-1], frames[1:], strict=True):
        assert a.shape == b.shape
        assert np.mean(np.any(a != b, axis=2)) > 0.002  # the vehicle and its cavity moved


def test_the_transom_contact_is_marked_when_it_happens(tmp_path):
    """Paper mode with 3 deg deflection and alpha bounds plans a dive whose tail touches the
    cavity wall (docs/manoeuvres.md: 3.7 mm); the frames in contact carry the red marker and
    the red h0 line, the others only the legend's marker."""
    d3 = math.radians(3.0)
    res = solve_dive(DiveConfig(mesh="paper", bounds=DiveBounds(delta_N_max=d3, delta_F_max=d3,
                                                                alpha_max=d3)))
    assert res.success
    n = 16
    times = np.linspace(float(res.solution.t0), float(res.solution.tf), n)
    h0 = transom_immersion(res, times)
    touching = h0 > 0.0
    assert touching.any() and not touching.all()
    path = animation.animate(res, tmp_path / "a.gif", frames=n)
    frames, _ = _frames(path)

    def red(f):  # tab:red is (214, 39, 40); the GIF palette moves it a little
        return int(np.sum((f[..., 0] > 170) & (f[..., 1] < 90) & (f[..., 2] < 90)))

    counts = np.array([red(f) for f in frames])
    assert counts[touching].min() > 1.5 * counts[~touching].max()


def test_bad_arguments_are_refused(tmp_path, reduced_dive):
    res = reduced_dive
    with pytest.raises(ValueError, match="frames"):
        animation.animate(res, tmp_path / "a.gif", frames=1)
    with pytest.raises(ValueError, match="fps"):
        animation.animate(res, tmp_path / "a.gif", fps=0)
    with pytest.raises(ValueError, match="exaggeration"):
        animation.animate(res, tmp_path / "a.gif", exaggeration=-1.0)
