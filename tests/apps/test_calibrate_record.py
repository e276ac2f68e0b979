"""`calibrate record`: K-frame averaging per point, prompts from stdin, the points CSV `fit` reads;
on sim:// the typed distances drive the simulated stage, a typo re-prompts, Ctrl-C keeps the points."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from circumsense.apps.calibrate_record import _lines, average_frames, record_points
from circumsense.calibration import read_points_csv
from circumsense.errors import CalibrationError
from circumsense.messages import RawFrame


class ListSource:
    """A Source over a fixed list of frames; ``read`` pops one (None when empty)."""

    def __init__(self, frames: list[RawFrame]) -> None:
        self.frames = list(frames)

    def read(self, timeout_s: float | None = None) -> RawFrame | None:
        return self.frames.pop(0) if self.frames else None

    def __iter__(self):
        return iter(self.frames)

    def health(self) -> None:
        return None

    def close(self) -> None:
        pass


class PerPointSource(ListSource):
    """Emits no pending frames; each point's frames appear after the confirmation (read(0) is empty)."""

    def __init__(self, per_point: list[list[RawFrame]]) -> None:
        super().__init__([])
        self.per_point = per_point

    def read(self, timeout_s: float | None = None) -> RawFrame | None:
        if timeout_s == 0.0:
            return None
        if not self.frames and self.per_point:
            self.frames = self.per_point.pop(0)
        return super().read(timeout_s)


def _f(readings: list[float]) -> RawFrame:
    return RawFrame(t_s=0.0, seq=0, readings_counts=np.array(readings), cable_lengths_mm=np.zeros(3))


def test_average_frames_is_the_per_unit_mean_skipping_nan() -> None:
    """Unit channels (2, 0): frames [10,_,1] [20,_,3] [NaN,_,5] → ch2 mean 3, ch0 mean 15 (NaN skipped)."""
    src = ListSource([_f([10, 0, 1]), _f([20, 0, 3]), _f([np.nan, 0, 5])])
    mean, n = average_frames(src, 3, channels=(2, 0))
    assert n == 3
    np.testing.assert_array_equal(mean, [3.0, 15.0])


def test_record_points_prompted_grid_with_override_and_stop() -> None:
    per_point = [[_f([100, 200])] * 4, [_f([110, 190])] * 4, [_f([0, 0])] * 4]
    src = PerPointSource(per_point)
    out = io.StringIO()
    pts = record_points(src, (0, 1), k_frames=4, distances_mm=[1.0, 2.0, 3.0],
                        stdin=io.StringIO("\n2.05\nq\n"), out=out)
    np.testing.assert_array_equal(pts.distance_mm, [1.0, 2.05])
    np.testing.assert_array_equal(pts.readings_counts, [[100, 200], [110, 190]])
    np.testing.assert_array_equal(pts.n_frames, [4, 4])
    assert "point 3/3" in out.getvalue()


def test_a_typo_reprompts_the_same_point_instead_of_ending_the_session() -> None:
    per_point = [[_f([100, 200])] * 2, [_f([110, 190])] * 2]
    out = io.StringIO()
    pts = record_points(PerPointSource(per_point), (0, 1), k_frames=2, distances_mm=[1.0, 2.0],
                        stdin=io.StringIO("1,5\n-1\n\nnan\n2.1\n"), out=out)
    np.testing.assert_array_equal(pts.distance_mm, [1.0, 2.1])
    np.testing.assert_array_equal(pts.readings_counts, [[100, 200], [110, 190]])
    text = out.getvalue()
    assert "'1,5': expected a distance in mm" in text and "'-1': expected" in text and "'nan'" in text
    assert text.count("point 1/2") == 3 and text.count("point 2/2") == 2
    assert not pts.interrupted


def test_no_frames_is_an_error_naming_the_point() -> None:
    with pytest.raises(CalibrationError, match=r"point 1 at 1\.0 mm: no frames"):
        record_points(ListSource([]), (0, 1), k_frames=1, stdin=io.StringIO("1.0\n"), out=io.StringIO())


class InterruptAfter(io.StringIO):
    """stdin whose reading raises KeyboardInterrupt (Ctrl-C) after ``n`` lines."""

    def __init__(self, text: str, n: int) -> None:
        super().__init__(text)
        self.left = n

    def __iter__(self):  # type: ignore[no-untyped-def]
        return self

    def __next__(self) -> str:
        if self.left == 0:
            raise KeyboardInterrupt
        self.left -= 1
        return self.readline()


def test_ctrl_c_keeps_the_points_recorded() -> None:
    per_point = [[_f([100, 200])] * 2, [_f([110, 190])] * 2, [_f([120, 180])] * 2]
    out = io.StringIO()
    pts = record_points(PerPointSource(per_point), (0, 1), k_frames=2, stdin=InterruptAfter("1\n2\n3\n", 2),
                        out=out)
    assert pts.interrupted
    np.testing.assert_array_equal(pts.distance_mm, [1.0, 2.0])
    np.testing.assert_array_equal(pts.readings_counts, [[100, 200], [110, 190]])
    assert "interrupted: keeping the 2 point(s)" in out.getvalue()


class FakeStage:
    """A stage that takes 3 frames to arrive; frames report the stage position as their reading."""

    def __init__(self) -> None:
        self.target = 0.0
        self.arrive = 0
        self.moves: list[float] = []

    def move_to(self, distance_mm: float) -> int:
        self.moves.append(distance_mm)
        self.target = distance_mm
        self.arrive = self.seq + 3
        return self.arrive

    seq = 0

    def arrived(self, seq: int) -> bool:
        return seq >= self.arrive

    def position_mm(self, seq: int) -> float:
        return self.target if seq >= self.arrive else -1.0


class StageSource(ListSource):
    """Frames whose readings are the stage's position (-1 while travelling), numbered in order."""

    def __init__(self, stage: FakeStage) -> None:
        super().__init__([])
        self.stage = stage

    def read(self, timeout_s: float | None = None) -> RawFrame | None:
        if timeout_s == 0.0:
            return None
        seq = self.stage.seq
        self.stage.seq += 1
        v = self.stage.position_mm(seq)
        return RawFrame(t_s=seq / 100, seq=seq, readings_counts=np.array([v, 10 * v]), cable_lengths_mm=np.zeros(3))


def test_with_a_stage_the_typed_distance_moves_it_and_only_arrived_frames_count() -> None:
    stage = FakeStage()
    out = io.StringIO()
    pts = record_points(StageSource(stage), (0, 1), k_frames=4, distances_mm=[0.5, 1.0], stdin=io.StringIO("\n1.25\n"),
                        out=out, stage=stage)
    assert stage.moves == [0.5, 1.25]
    np.testing.assert_array_equal(pts.readings_counts, [[0.5, 5.0], [1.25, 12.5]])  # no -1: none in transit
    assert "stage  1.250 mm" in out.getvalue()  # the live reading while it moved


def _cli(*args: str, stdin: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "circumsense", *args], input=stdin, capture_output=True,
                          text=True, timeout=timeout)


def test_cli_on_sim_drives_the_simulated_stage_and_fit_succeeds(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """End to end: 60 points from contact to 6 mm typed at the prompts (one typo among them) on
    sim://; the points are the simulated units' stage response at the typed distances (not the
    demo's plates), and `calibrate fit` on them fits every unit with R² > 0.99."""
    from circumsense.config import load_config
    from circumsense.sim.device import make_sim_source

    points, calib = tmp_path / "points.csv", tmp_path / "calibration.json"
    lines = ["", "", "0.2O", ""] + [""] * 57
    r = _cli("calibrate", "record", "--port", "sim://?seed=1&pace=fast", "--out", str(points),
             "--distances", "0:6:60", "--frames", "10", stdin="\n".join(lines) + "\n")
    assert r.returncode == 0, r.stderr
    assert "'0.2O': expected a distance in mm" in r.stdout
    d, readings, _names = read_points_csv(points)
    np.testing.assert_allclose(d, np.linspace(0, 6, 60))
    expected = make_sim_source(load_config(), 1).stage_points(distance_mm=d).readings_counts
    # the same units at the same distances, other noise draws: close everywhere but where a spike
    # (5-50 counts in 0.2 % of samples, 10 averaged per point) landed in one of the two sessions
    off = np.abs(readings - expected) > 4.0 + 0.03 * expected
    assert off.mean() < 0.05 and np.all(np.abs(readings - expected) < 12.0 + 0.03 * expected)
    assert np.all(np.median(np.abs(readings - expected), axis=0) < 2.0)
    r = _cli("calibrate", "fit", str(points), "--out", str(calib), stdin="")
    assert r.returncode == 0, r.stderr
    units = json.loads(calib.read_text())["units"]
    assert len(units) == 4 and all(u["r2"] > 0.99 for u in units), [u["r2"] for u in units]


def test_cli_on_sim_with_another_scene_is_refused(tmp_path) -> None:  # type: ignore[no-untyped-def]
    r = _cli("calibrate", "record", "--port", "sim://?scene=tube&bore_mm=13", "--out", str(tmp_path / "p.csv"),
             stdin="1\n")
    assert r.returncode == 2
    assert "scene=stage" in r.stderr and "scene=tube" in r.stderr and "Traceback" not in r.stderr


@pytest.fixture
def ctrl_c_handled():  # type: ignore[no-untyped-def]
    """Ctrl-C raises KeyboardInterrupt here and in children for the test, as in a terminal: a test run
    started in the background by a shell without job control inherits SIGINT ignored, and a child keeps
    an ignored SIGINT across exec (Python then installs no handler for it)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.mark.usefixtures("ctrl_c_handled")
def test_cli_ctrl_c_writes_the_points_recorded(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Four distances typed, then Ctrl-C at the fifth prompt: the file holds the four; exit 130."""
    out = tmp_path / "points.csv"
    # faulthandler: if the child hangs, SIGABRT makes it print every thread's stack to stderr (once
    # seen hanging under load after the Ctrl-C; never reproduced alone).
    env = {**os.environ, "PYTHONFAULTHANDLER": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "circumsense", "calibrate", "record", "--port",
                             "sim://?seed=2&pace=fast", "--out", str(out), "--frames", "5"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert proc.stdin is not None and proc.stdout is not None
    seen = threading.Event()
    text: list[str] = []

    def watch() -> None:
        assert proc.stdout is not None
        while True:
            ch = proc.stdout.read(1)
            if not ch:
                return
            text.append(ch)
            if "point 5:" in "".join(text[-20:]):
                seen.set()

    reader = threading.Thread(target=watch, daemon=True)
    reader.start()
    proc.stdin.write("0.5\n1.0\n1.5\n2.0\n")
    proc.stdin.flush()
    assert seen.wait(60), "".join(text)
    proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(60)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        _, err = proc.communicate(timeout=30)
        raise AssertionError(f"no exit 60 s after Ctrl-C; the child's threads:\n{err[-4000:]}") from None
    assert code == 130
    reader.join(10)
    d, readings, _names = read_points_csv(out)
    np.testing.assert_array_equal(d, [0.5, 1.0, 1.5, 2.0])
    assert readings.shape == (4, 4)
    assert "interrupted" in "".join(text)


def test_cli_on_sim_with_piped_stdin_writes_a_points_file_fit_can_read(tmp_path) -> None:
    out = tmp_path / "points.csv"
    r = subprocess.run([sys.executable, "-m", "circumsense", "calibrate", "record", "--port", "sim://?seed=1",
                        "--out", str(out), "--distances", "1:3:5", "--frames", "3"],
                       input="\n\n2.2\n\n\n", capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    d, readings, names = read_points_csv(out)
    np.testing.assert_array_equal(d, [1.0, 1.5, 2.2, 2.5, 3.0])
    assert readings.shape == (5, 4)
    assert names == ("ring0/u0", "ring0/u1", "ring0/u2", "ring0/u3")
    assert np.all((readings >= 0) & (readings <= 1023))


@pytest.mark.usefixtures("ctrl_c_handled")
def test_a_ctrl_c_landing_on_another_thread_interrupts_the_prompt_before_any_input() -> None:
    """The signal handled by a worker thread still interrupts a stdin prompt that has no input: the
    prompt raises KeyboardInterrupt before the worker, much later, writes a line (a read blocked on
    stdin would only notice the Ctrl-C once that line arrived)."""
    r, w = os.pipe()
    wrote = threading.Event()
    with os.fdopen(r, "r") as stdin, os.fdopen(w, "w") as feed:
        def worker() -> None:
            time.sleep(0.3)
            signal.raise_signal(signal.SIGINT)  # runs the C-level handler on this thread
            time.sleep(3.0)
            wrote.set()
            feed.write("1.0\n")  # unblocks a read that ignored the signal, so the test cannot hang
            feed.flush()

        t = threading.Thread(target=worker, daemon=True)
        t.start()
        with pytest.raises(KeyboardInterrupt):
            next(_lines(stdin))
        interrupted_before_input = not wrote.is_set()
        t.join()
    assert interrupted_before_input, "the Ctrl-C was only noticed when a line arrived"


def test_lines_from_a_pipe_split_and_keep_an_unterminated_last_line() -> None:

    r, w = os.pipe()
    os.write(w, b"0.5\n1.0\r\n1.5")
    os.close(w)
    with os.fdopen(r, "r") as stdin:
        assert list(_lines(stdin)) == ["0.5", "1.0", "1.5"]
