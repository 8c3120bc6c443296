"""A stand-in for rpsr_jax.train.loop used by the CLI tests that check parsing
and directories only: it writes the run directory the way the trainer does
(RunDir.create, a few episodes, finalize) without training anything."""

import json
import sys
import types

import numpy as np

from rpsr_jax.train.results import RunDir


def train(cfg, run_dir):
    rd = RunDir.create(run_dir, cfg)
    n = cfg.train.episodes
    for s in range(cfg.seeds):
        rd.append_episodes(
            np.full(n, s), np.arange(n), np.arange(n, dtype=float) + s, np.full(n, 10), 10 * np.arange(1, n + 1)
        )
    (rd.path / "fake_train_called.json").write_text(json.dumps({"run_dir": str(run_dir), "seeds": cfg.seeds}))
    return rd.finalize()


def install():
    mod = types.ModuleType("rpsr_jax.train.loop")
    mod.train = train
    sys.modules["rpsr_jax.train.loop"] = mod


def run_calls(calls_json, out_json):
    """Run the CLI (over the stand-in trainer) once for each ``[cwd, argv]`` of ``calls_json``, in this
    process and in order, and write each call's exit status, stdout and stderr to ``out_json``.

    One process imports the CLI once for many calls, where a process per call would import it each
    time; each call's output is that of file descriptors 1 and 2, so whatever writes there is caught.
    """
    import contextlib
    import os
    import tempfile
    import traceback

    install()
    from experiments.run import main

    with open(calls_json) as f:
        calls = json.load(f)
    results = []
    for cwd, argv in calls:
        os.chdir(cwd)
        sys.argv = ["run", *argv]
        with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
            saved = [os.dup(1), os.dup(2)]
            os.dup2(out.fileno(), 1)
            os.dup2(err.fileno(), 2)
            code = 0
            try:
                main()
            except SystemExit as e:
                if isinstance(e.code, str):
                    print(e.code, file=sys.stderr)
                code = e.code if isinstance(e.code, int) else 0 if e.code is None else 1
            except BaseException:
                traceback.print_exc()
                code = 1
            finally:
                with contextlib.suppress(Exception):
                    sys.stdout.flush()
                    sys.stderr.flush()
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
                for fd in saved:
                    os.close(fd)
            out.seek(0)
            err.seek(0)
            results.append(dict(returncode=code, stdout=out.read(), stderr=err.read()))
    with open(out_json, "w") as f:
        json.dump(results, f)
