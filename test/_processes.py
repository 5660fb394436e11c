"""Node processes in tests: stop one with a signal and check that it ended cleanly."""
from __future__ import annotations

import subprocess


def stop_cleanly(proc: subprocess.Popen, sig: int, timeout: float) -> str:
    """Send ``sig`` to a running node process, wait up to ``timeout`` s for it and return its output;
    assert that it exited with status 0 and printed no traceback (killed, and the assertion fails,
    if it is still running then)."""
    try:
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise AssertionError(f'still running {timeout:g} s after signal {sig}: {out[-3000:]}') from None
    assert proc.returncode == 0, out[-3000:]
    assert 'Traceback' not in out, out[-3000:]
    return out
