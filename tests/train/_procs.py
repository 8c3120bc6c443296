"""Shared by the SIGKILL tests: kill a training process mid-run."""

import os
import signal
import time
from pathlib import Path


def kill_mid_run(p, run_dir, min_step: int = 2, timeout: float = 900) -> None:
    """SIGKILLs process ``p`` once ``run_dir`` holds a checkpoint of chunk >= ``min_step`` and episode rows.

    Raises AssertionError if the run ends before that (its budget is too small to be killed mid-run).
    """
    run_dir = Path(run_dir)
    ckpts, deadline = run_dir / "checkpoints", time.time() + timeout
    while time.time() < deadline and p.poll() is None:
        steps = [d for d in ckpts.iterdir() if d.name.isdigit()] if ckpts.exists() else []
        if any(int(d.name) >= min_step for d in steps) and (run_dir / "episodes.csv").exists():
            break
        time.sleep(0.05)
    assert p.poll() is None, "the run finished before it could be killed: give it a larger budget"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
