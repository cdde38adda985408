"""The launcher's progress bar: its rate and ETA follow the stepping, not the cold start."""
import io

from coupling.supervisor import COMPILE_HINT_AFTER, RATE_WINDOW, Supervisor


def _show(sup, step, wall, steps=1200):
    sup.progress = {"step": step, "steps": steps, "t": step * 5e-4, "end": steps * 5e-4,
                    "wall": wall}
    sup._samples.append((wall, step))
    sup._bar()
    return sup.stream.getvalue().splitlines()[-1]


def test_eta_follows_the_recent_rate_after_a_compiling_first_step():
    """Step 1 after 100 s of numba compiling, then 10 steps/s: the ETA is the time the
    remaining steps take at 10 steps/s (the rate since the start gave 70433 s at step 2)."""
    sup = Supervisor(stream=io.StringIO())
    assert _show(sup, 1, 100.0).endswith("-- steps/s  ETA --")
    assert "10.0 steps/s  ETA 120 s" in _show(sup, 2, 100.1)
    for k in range(1, 40):                      # 10 steps/s for 39 s
        line = _show(sup, 2 + 10 * k, 100.1 + k)
    assert "10.0 steps/s" in line and f"ETA {(1200 - 392) / 10:.0f} s" in line
    # a slowdown to 2 steps/s shows fully once it fills the window
    for k in range(1, int(RATE_WINDOW) + 2):
        line = _show(sup, 392 + 2 * k, 139.1 + k)
    assert "2.0 steps/s" in line, line
    assert len(sup._samples) <= RATE_WINDOW + 3


def test_a_slow_first_step_is_explained_once():
    sup = Supervisor(stream=io.StringIO())
    sup._compile_hint()
    assert sup.stream.getvalue() == ""               # not before COMPILE_HINT_AFTER
    sup._started -= COMPILE_HINT_AFTER + 1.0
    sup._compile_hint()
    sup._compile_hint()
    out = sup.stream.getvalue()
    assert out.count("numba") == 1 and "cache" in out
    late = Supervisor(stream=io.StringIO())          # stepping already: nothing to explain
    late._started -= COMPILE_HINT_AFTER + 1.0
    _show(late, 1, 5.0)
    late._compile_hint()
    assert "numba" not in late.stream.getvalue()
