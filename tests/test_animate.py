"""`robofish animate`: a GIF of a trace with one frame per 1/fps of simulated time (MP4 where
ffmpeg is installed), written atomically; bad arguments are one line."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from robofish_cosim.cli import main as cli
from robofish_cosim.figures.animate import Motion, ffmpeg_available, frame_times
from robofish_cosim.paths import SCENARIO_DIR


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    """1 s of swimming into a head-on current of 0.1 m/s from the start."""
    from robofish_cosim.experiments.single_run.run import run_scenario
    out = tmp_path_factory.mktemp("run")
    sc = out / "current.toml"
    sc.write_text((SCENARIO_DIR / "head_on_current.toml").read_text().replace("start = 10.0", "start = 0.0"))
    run_scenario(sc, out / "run", duration=1.0, plots=False)
    return out / "run" / "trace.mcap"


def test_a_short_gif_has_one_frame_per_step_of_video_time(trace, tmp_path, capsys):
    out = tmp_path / "fish.gif"
    assert cli(["animate", str(trace), "--out", str(out), "--fps", "10", "--start", "0.2", "--end", "0.7"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out}"
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.n_frames == 6  # 0.2, 0.3, ..., 0.7 s
        frames = []
        for i in (0, gif.n_frames - 1):
            gif.seek(i)
            frames.append(np.asarray(gif.convert("RGB"), dtype=int))
    assert np.abs(frames[0] - frames[1]).sum() > 0  # the fish moved (and the clock)
    assert [p.name for p in tmp_path.iterdir()] == ["fish.gif"]  # no temporary file left
    # twice as fast: half the frames
    assert cli(["animate", str(trace), "--out", str(out), "--fps", "10", "--speed", "2", "--end", "0.6"]) == 0
    with Image.open(out) as gif:
        assert gif.n_frames == 4  # 0, 0.2, 0.4, 0.6 s


def test_the_drawing_follows_the_trace(trace):
    m = Motion.of_trace(trace)
    assert len(m.t) == 101 and m.name == "head_on_current"
    assert np.allclose(m.current[1:], [-0.1, 0.0])  # the current the fish meets, for its arrow
    assert m.body.length == pytest.approx(0.80, abs=0.005)
    outlines, fin = m.body.outlines_world(m.x[-1], m.y[-1], m.psi[-1], m.theta[-1])
    assert np.allclose(outlines[0].mean(axis=0), [m.x[-1], m.y[-1]])  # the head ellipse around the head origin
    assert np.linalg.norm(fin[1] - fin[0]) == pytest.approx(m.body.fin_chord)
    assert np.allclose(frame_times(0.0, 1.0, 20, 1.0), np.arange(21) / 20)


def test_mp4_without_ffmpeg_falls_back_to_gif_and_bad_names_are_refused(trace, tmp_path, capsys):
    if ffmpeg_available():
        out = tmp_path / "fish.mp4"
        assert cli(["animate", str(trace), "--out", str(out), "--fps", "5", "--end", "0.4"]) == 0
        assert out.read_bytes()[4:8] == b"ftyp"
    else:
        assert cli(["animate", str(trace), "--out", str(tmp_path / "fish.mp4"), "--fps", "5", "--end", "0.4"]) == 0
        assert "ffmpeg is not installed" in capsys.readouterr().out
        with Image.open(tmp_path / "fish.gif") as gif:
            assert gif.n_frames == 3
    assert cli(["animate", str(trace), "--out", str(tmp_path / "fish.png")]) == 2
    assert capsys.readouterr().err.strip() == f"robofish animate: {tmp_path / 'fish.png'}: expected a .mp4 or .gif file name"
    assert cli(["animate", str(trace), "--out", str(tmp_path / "x.gif"), "--fps", "0"]) == 2
    assert "--fps 0.0: expected a number > 0" in capsys.readouterr().err


@pytest.mark.parametrize("argv, expected", [
    (["--fps", "1e9"], "robofish animate: --fps 1e+09: expected at most 120 frames per second of video"),
    (["--fps", "100", "--speed", "1e-6"], "robofish animate: 100000001 frames: expected at most 1747 (a GIF's frames "
                                          "are held in memory, 1.2 MB each, at most 2 GiB); lower --fps, raise --speed "
                                          "or animate a part of the trace with --start/--end"),
    (["--fps", "100", "--speed", "0.01"], "robofish animate: 10001 frames: expected at most 1747 (a GIF's frames are "
                                          "held in memory, 1.2 MB each, at most 2 GiB); lower --fps, raise --speed or "
                                          "animate a part of the trace with --start/--end"),
])
def test_an_animation_beyond_the_budget_is_refused_up_front(trace, tmp_path, capsys, argv, expected):
    out = tmp_path / "x.gif"
    assert cli(["animate", str(trace), "--out", str(out)] + argv) == 2
    assert capsys.readouterr().err.strip() == expected
    assert not out.exists() and not list(tmp_path.iterdir())


def test_an_mp4_streams_its_frames_and_has_a_budget_of_its_own():
    from robofish_cosim.errors import InputError
    from robofish_cosim.figures.animate import MAX_FRAMES, check_frame_budget
    check_frame_budget(MAX_FRAMES, gif=False, dpi=100)  # far beyond a GIF's memory, within the MP4's budget
    with pytest.raises(InputError, match=rf"^{MAX_FRAMES + 1} frames: expected at most {MAX_FRAMES} \(the budget of an "
                                         "animation\)"):
        check_frame_budget(MAX_FRAMES + 1, gif=False, dpi=100)
