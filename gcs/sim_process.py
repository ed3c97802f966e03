"""The bundled simulator as a child process (for ``python -m gcs demo`` and tests).

Starts ``python -m vehicle_sim --config FILE --base-port 0`` so every endpoint gets an
ephemeral port on 127.0.0.1, reads its ``READY {json}`` line for the ports, and stops it
(SIGTERM, then SIGKILL) on exit, whatever happened. ``workers`` K > 1 runs it with
``--workers K`` (physics in that process, the endpoints in K worker processes that die
with it; their ids in :attr:`SimulatorProcess.worker_pids`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import TracebackType


class SimulatorError(RuntimeError):
    """The simulator did not start (its own error message is included)."""


class SimulatorProcess:
    def __init__(self, config_path: Path | str, *, speedup: float = 1.0,
                 startup_delay_s: float | None = None, host: str = "127.0.0.1",
                 ready_timeout_s: float = 30.0, workers: int = 1,
                 cpu_policy: str | None = None) -> None:
        self.config_path = str(config_path)
        self.speedup = speedup
        self.startup_delay_s = startup_delay_s
        self.host = host
        self.ready_timeout_s = ready_timeout_s
        self.workers = workers
        self.cpu_policy = cpu_policy  # None: no --cpu-policy, it keeps the policy it inherits
        self.proc: subprocess.Popen[str] | None = None
        self.ports: dict = {}
        self._stderr_tail: list[str] = []

    def __enter__(self) -> SimulatorProcess:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def start(self) -> None:
        cmd = [sys.executable, "-m", "vehicle_sim", "--config", self.config_path,
               "--base-port", "0", "--host", self.host, "--speedup", str(self.speedup)]
        if self.startup_delay_s is not None:
            cmd += ["--startup-delay", str(self.startup_delay_s)]
        if self.workers != 1:
            cmd += ["--workers", str(self.workers)]
        if self.cpu_policy is not None:
            cmd += ["--cpu-policy", self.cpu_policy]
        root = str(Path(__file__).resolve().parent.parent)
        env = dict(os.environ)
        env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=env, cwd=root,
                                     start_new_session=True)  # Ctrl-C reaches us, not it
        threading.Thread(target=self._drain_stderr, daemon=True).start()
        ready: list[str] = []

        def read_ready() -> None:
            assert self.proc is not None and self.proc.stdout is not None
            for line in self.proc.stdout:
                if line.startswith("READY "):
                    ready.append(line[len("READY "):])
                    break
        reader = threading.Thread(target=read_ready, daemon=True)
        reader.start()
        reader.join(self.ready_timeout_s)
        if not ready:
            self.stop()
            tail = "".join(self._stderr_tail[-5:]).strip()
            raise SimulatorError(f"simulator did not start: {tail or 'no READY line'}")
        self.ports = json.loads(ready[0])
        threading.Thread(target=self._drain_stdout, daemon=True).start()

    def _drain_stderr(self) -> None:
        assert self.proc is not None and self.proc.stderr is not None
        for line in self.proc.stderr:
            self._stderr_tail.append(line)
            del self._stderr_tail[:-50]

    def _drain_stdout(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for _line in self.proc.stdout:
            pass

    @property
    def worker_pids(self) -> list[int]:
        """The endpoint workers' process ids ([] with one process)."""
        return [int(p) for p in self.ports.get("workers", [])]

    def connections(self) -> dict[str, str]:
        host = self.ports.get("host", self.host)
        return {name: f"udpout:{host}:{port}" for name, port in self.ports["vessels"].items()}

    def tracker_connection(self) -> str:
        return f"udpout:{self.ports.get('host', self.host)}:{self.ports['tracker']}"

    def stop(self, timeout_s: float = 10.0) -> int | None:
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            p.terminate()
            deadline = time.monotonic() + timeout_s
            while p.poll() is None and time.monotonic() < deadline:
                try:
                    p.wait(timeout=0.1)
                except subprocess.TimeoutExpired:
                    continue
            if p.poll() is None:
                p.kill()
                p.wait()
        return p.returncode
