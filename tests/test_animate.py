"""`robofish animate`: an MP4 (ffmpeg through imageio-ffmpeg) or GIF of a trace with one frame
per 1/fps of simulated time, written atomically, a progress bar on stderr; bad arguments are
one line; the blitted frames are the pictures a whole redraw makes."""
from __future__ import annotations

import sys

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from robofish_cosim.cli import main as cli
from robofish_cosim.errors import InputError
from robofish_cosim.figures import animate
from robofish_cosim.figures.animate import (BODY_COLOR, MAX_FRAMES, FrameRenderer, Motion, check_frame_budget,
                                            ffmpeg_available, frame_times)
from robofish_cosim.paths import SCENARIO_DIR
from test_cli_errors import _as_on_a_terminal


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


def _orange_pixels(rgb: np.ndarray) -> int:
    """Pixels of the fish's body colour."""
    body = np.array([int(BODY_COLOR[i:i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(rgb[:, :, :3].astype(int) - body).max(axis=2) < 40).sum())


def test_an_mp4_is_the_default_and_ffmpeg_reads_its_frames_back(trace, tmp_path, capsys):
    assert ffmpeg_available()  # imageio-ffmpeg is a dependency: its own ffmpeg, no system one needed
    out = tmp_path / "fish.mp4"
    assert cli(["animate", str(trace), "--out", str(out), "--fps", "10", "--end", "0.5", "--dpi", "50"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out}"
    frames = imageio_ffmpeg.read_frames(str(out))
    meta = next(frames)
    assert meta["size"] == (320, 240) and meta["fps"] == pytest.approx(10)
    pictures = [np.frombuffer(f, np.uint8).reshape(240, 320, 3) for f in frames]
    assert len(pictures) == 6  # 0, 0.1, ..., 0.5 s
    assert all(_orange_pixels(p) > 100 for p in pictures)  # the fish's body, each frame
    drawn = FrameRenderer(Motion.of_trace(trace), view=2.0, dpi=50).frame(30)  # 0.3 s
    assert np.abs(pictures[3].astype(int) - drawn).mean() < 3  # H.264 is lossy, the picture is kept
    assert [p.name for p in tmp_path.iterdir()] == ["fish.mp4"]
    # without --out: animation.mp4 beside the trace
    assert cli(["animate", str(trace), "--end", "0.2", "--quiet"]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {trace.parent / 'animation.mp4'}"
    assert (trace.parent / "animation.mp4").read_bytes()[4:8] == b"ftyp"


def test_without_imageio_ffmpeg_an_mp4_becomes_a_gif_said_once(trace, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # `import imageio_ffmpeg` fails
    assert not ffmpeg_available()
    assert cli(["animate", str(trace), "--out", str(tmp_path / "fish.mp4"), "--fps", "5", "--end", "0.4"]) == 0
    gif = tmp_path / "fish.gif"
    assert capsys.readouterr().out.splitlines() == [animate.NO_FFMPEG.format(gif=gif), f"wrote {gif}"]
    assert "pip install imageio-ffmpeg" in animate.NO_FFMPEG
    with Image.open(gif) as g:
        assert g.format == "GIF" and g.n_frames == 3
        g.seek(2)
        shown = np.asarray(g.convert("RGB"), dtype=int)
    drawn = FrameRenderer(Motion.of_trace(trace), view=2.0, dpi=100).frame(40)  # 0.4 s
    assert (np.abs(shown - drawn).max(axis=2) > 20).mean() < 0.005  # one palette for all: the grid's grey kept
    assert [p.name for p in tmp_path.iterdir()] == ["fish.gif"]


DPI_RANGE = "expected a whole number from 20 to 519 (a frame is 6.4 x 4.8 in, at most 8294400 pixels)"


@pytest.mark.parametrize("argv, expected", [
    (["--out", "{tmp}/fish.png"], "{tmp}/fish.png: expected a .mp4 or .gif file name"),
    (["--fps", "0"], "--fps 0: expected 1 to 60 frames per second of video"),
    (["--fps", "61"], "--fps 61: expected 1 to 60 frames per second of video"),
    (["--fps", "1e9"], "--fps 1e+09: expected 1 to 60 frames per second of video"),
    (["--fps", "nan"], "--fps nan: expected 1 to 60 frames per second of video"),
    (["--speed", "-1"], "--speed -1: expected a number > 0"),
    (["--view", "inf"], "--view inf: expected a number > 0"),
    (["--dpi", "10"], "--dpi 10: " + DPI_RANGE),
    (["--dpi", "600"], "--dpi 600: " + DPI_RANGE),
    (["--dpi", "72.5"], "--dpi 72.5: " + DPI_RANGE),
])
def test_arguments_out_of_bounds_are_refused_in_one_line(trace, tmp_path, capsys, argv, expected):
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert cli(["animate", str(trace), "--out", str(tmp_path / "x.mp4")] + argv) == 2
    out, err = capsys.readouterr()
    assert err.strip() == "robofish animate: " + expected.format(tmp=tmp_path) and out == ""
    assert not list(tmp_path.iterdir())


def test_an_mp4_in_a_missing_folder_is_one_line(trace, tmp_path, capsys):
    out = tmp_path / "missing" / "fish.mp4"
    assert cli(["animate", str(trace), "--out", str(out), "--end", "0.2"]) == 2
    assert _as_on_a_terminal(capsys.readouterr().err) == [f"robofish animate: {out}: No such file or directory"]


def test_the_progress_bar_is_on_stderr_and_erased_before_an_error(trace, tmp_path, capsys, monkeypatch):
    out = tmp_path / "fish.gif"
    assert cli(["animate", str(trace), "--out", str(out), "--fps", "10", "--end", "0.5"]) == 0
    shown_out, err = capsys.readouterr()
    assert shown_out.strip() == f"wrote {out}"
    assert _as_on_a_terminal(err)[-1].startswith("fish.gif: 100%") and "6/6" in err
    assert cli(["animate", str(trace), "--out", str(out), "--fps", "10", "--end", "0.5", "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    drawn = FrameRenderer.frame

    def third_frame_fails(self, k, fast=True):
        if k >= 20:
            raise InputError("the third frame failed")
        return drawn(self, k, fast)
    monkeypatch.setattr(FrameRenderer, "frame", third_frame_fails)
    out.unlink()
    assert cli(["animate", str(trace), "--out", str(tmp_path / "fish.mp4"), "--fps", "10", "--end", "0.5"]) == 2
    shown_out, err = capsys.readouterr()
    assert "fish.mp4: " in err and "/6 " in err  # the bar was drawn, then erased
    assert _as_on_a_terminal(err) == ["robofish animate: the third frame failed"], err
    assert not list(tmp_path.iterdir())  # nor any part of the video


def test_a_blitted_frame_is_the_picture_a_whole_redraw_makes(trace):
    """The fast path (the figure laid out once, only what moves drawn) against the figure drawn
    whole at the same instant: the same pixels, with the current's arrow, the path and the axes
    all moved."""
    m = Motion.of_trace(trace)
    renderer = FrameRenderer(m, view=1.0, dpi=80)
    try:
        seen = []
        for k in (0, 37, 100, 5):
            fast = renderer.frame(k).astype(int)
            whole = renderer.frame(k, fast=False).astype(int)
            assert fast.shape == (384, 512, 3)
            assert np.abs(fast - whole).max() <= 8 and (np.abs(fast - whole) > 0).mean() < 1e-3, k
            assert _orange_pixels(fast) > 300
            seen.append(fast)
        assert np.abs(seen[1] - seen[2]).sum() > 0  # the frames do differ: the fish swims
        blue = np.array([0x1a, 0x5c, 0xff])  # the current's arrow (0.1 m/s head-on: 0.3 m long)
        assert (np.abs(seen[2] - blue).max(axis=2) < 30).sum() > 50
    finally:
        renderer.close()


@pytest.mark.parametrize("argv, expected", [
    (["--fps", "50", "--speed", "1e-6"], "robofish animate: 50000001 frames: expected at most 6990 (a GIF's frames "
                                         "are held in memory, 0.3 MB each, at most 2 GiB); lower --fps, raise --speed "
                                         "or animate a part of the trace with --start/--end"),
    (["--fps", "50", "--speed", "0.005"], "robofish animate: 10001 frames: expected at most 6990 (a GIF's frames are "
                                          "held in memory, 0.3 MB each, at most 2 GiB); lower --fps, raise --speed or "
                                          "animate a part of the trace with --start/--end"),
])
def test_an_animation_beyond_the_budget_is_refused_up_front(trace, tmp_path, capsys, argv, expected):
    out = tmp_path / "x.gif"
    assert cli(["animate", str(trace), "--out", str(out)] + argv) == 2
    assert capsys.readouterr().err.strip() == expected
    assert not out.exists() and not list(tmp_path.iterdir())


def test_an_mp4_streams_its_frames_and_has_a_budget_of_its_own():
    check_frame_budget(MAX_FRAMES, gif=False, dpi=100)  # far beyond a GIF's memory, within the MP4's budget
    with pytest.raises(InputError, match=rf"^{MAX_FRAMES + 1} frames: expected at most {MAX_FRAMES} \(the budget of an "
                                         r"animation\)"):
        check_frame_budget(MAX_FRAMES + 1, gif=False, dpi=100)
