"""formation.progress: redraw rate on a terminal, one line per ~10 % elsewhere."""

from __future__ import annotations

import io

from formation.progress import Progress


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class TTYStream(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_stream_prints_one_line_per_ten_percent() -> None:
    out = io.StringIO()
    clock = FakeClock()
    bar = Progress(200.0, "simulate", out, clock=clock)
    assert not bar.is_tty
    for k in range(2001):  # 0 .. 200 in steps of 0.1
        clock.now = k * 0.01
        bar.update(k * 0.1, wp=k // 700)
    bar.close()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert len(lines) == 11  # 0 %, 10 %, ..., 100 %, and close adds nothing new
    assert [int(ln.split()[1].rstrip("%")) for ln in lines] == list(range(0, 101, 10))
    assert lines[0].startswith("simulate")
    assert lines[-1].endswith("wp=2") and "200/200" in lines[-1]


def test_plain_stream_close_prints_an_unfinished_final_state() -> None:
    out = io.StringIO()
    bar = Progress(10.0, "gcs", out, clock=FakeClock())
    for v in (0.0, 2.0, 5.5):
        bar.update(v)
    bar.close()
    bar.close()  # idempotent
    lines = out.getvalue().splitlines()
    assert [ln.split()[1] for ln in lines] == ["0%", "20%", "55%"]


def test_tty_redraws_at_most_ten_times_a_second() -> None:
    out = TTYStream()
    clock = FakeClock()
    bar = Progress(100.0, "run", out, clock=clock)
    assert bar.is_tty
    for k in range(1001):  # one second of wall time, 1000 updates
        clock.now = k * 0.001
        bar.update(k / 10, ratio=0.5)
    text = out.getvalue()
    assert "\n" not in text  # one line, redrawn in place
    draws = text.count("\r")
    assert 10 <= draws <= 11
    bar.close()
    final = out.getvalue()
    assert final.endswith("\n") and final.count("\r") == draws + 1  # close draws the skipped last state
    last = final.rstrip("\n").split("\r")[-1]
    assert "[" + "#" * 28 + "]" in last and "100%" in last and "ratio=0.5" in last


def test_tty_shorter_line_overwrites_the_longer_one() -> None:
    out = TTYStream()
    clock = FakeClock()
    bar = Progress(10.0, "x", out, clock=clock)
    bar.update(1.0, note="a long message here")
    clock.now = 1.0
    bar._fields.clear()
    bar.update(2.0)
    first, second = out.getvalue().split("\r")[1:]
    assert len(second) >= len(first)  # padded with spaces
    assert "20%" in second and "eta" in second


def test_unknown_total_does_not_divide_by_zero() -> None:
    out = io.StringIO()
    bar = Progress(0.0, "wait", out, clock=FakeClock())
    bar.update(5.0)
    bar.close()
    assert bar.fraction == 0.0
    assert out.getvalue().splitlines()[-1].startswith("wait   0% 5/0")
