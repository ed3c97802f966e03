"""The UDP impairment relay (vehicle_sim/netem.py): statistics on a synthetic echo (counts,
not timing precision), reply-to-last-sender, blackholes, the CLI, and the ground station
completing a mission through 20 % loss and 100 ms delay."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.conftest import PAPER_CONFIG, ROOT
from vehicle_sim.netem import NetemRelay, parse_blackhole

pytestmark = pytest.mark.integration


def _poll(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


class Echo:
    """A UDP echo server on an ephemeral loopback port (its own thread)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.received = 0
        self.senders: set[tuple[str, int]] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.received += 1
            self.senders.add(addr)
            self.sock.sendto(data, addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


class Client:
    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.dest = ("127.0.0.1", port)
        self.got: list[tuple[int, float]] = []  # (id, rtt)
        self.sent_at: dict[int, float] = {}

    def send(self, k: int) -> None:
        self.sent_at.setdefault(k, time.monotonic())
        self.sock.sendto(k.to_bytes(4, "big"), self.dest)

    def pump(self) -> None:
        while True:
            try:
                data = self.sock.recv(64)
            except BlockingIOError:
                return
            k = int.from_bytes(data, "big")
            self.got.append((k, time.monotonic() - self.sent_at[k]))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def echo() -> Iterator[Echo]:
    e = Echo()
    try:
        yield e
    finally:
        e.close()


def _exchange(relay: NetemRelay, n: int, offset: int = 0, burst: int = 25) -> Client:
    """Send n numbered datagrams through port ``offset``, ``burst`` at a time, each burst
    once the relay has accounted for the last (so no socket buffer on a loaded machine
    overflows and every datagram is the relay's to drop or pass)."""
    c = Client(relay.listen_ports()[offset])
    sent = 0

    def settled() -> bool:
        c.pump()
        cnt = relay.counts(offset)
        up, down = cnt["up"], cnt["down"]
        up_out = up["received"] - up["dropped"] - up["blackholed"] + up["duplicated"]
        down_out = down["received"] - down["dropped"] - down["blackholed"] + down["duplicated"]
        return (up["received"] == sent and up["forwarded"] + up["send_errors"] == up_out
                and down["received"] == up["forwarded"]  # the echo answered each one
                and down["forwarded"] == down_out and len(c.got) == down["forwarded"])

    while sent < n:
        for _ in range(min(burst, n - sent)):
            c.send(sent)
            sent += 1
        try:
            _poll(settled, 20, "the relay to forward everything it will")
        except AssertionError:
            raise AssertionError((sent, relay.counts(offset), len(c.got))) from None
    return c


# what each impairment must do to n datagrams echoed through the relay: check(n, counts,
# the client's (id, round trip) list, the echo server)
def _transparent(n: int, cnt: dict, got: list, echo: Echo) -> None:
    assert sorted(k for k, _ in got) == list(range(n))
    assert cnt["up"]["forwarded"] == cnt["down"]["forwarded"] == n
    assert len(echo.senders) == 1  # one relay socket per target port


def _loss_up_only(n: int, cnt: dict, got: list, echo: Echo) -> None:
    dropped = cnt["up"]["dropped"]
    assert 0.16 * n <= dropped <= 0.24 * n, dropped  # 0.2 +- 4 sigma
    assert cnt["down"]["dropped"] == 0
    assert echo.received == n - dropped == len(got)


def _loss_both_ways(n: int, cnt: dict, got: list, echo: Echo) -> None:
    fraction = len(got) / n
    assert 0.42 <= fraction <= 0.56, fraction  # 0.7 * 0.7 = 0.49
    assert cnt["down"]["dropped"] > 0.2 * cnt["down"]["received"]


def _duplicated_up(n: int, cnt: dict, got: list, echo: Echo) -> None:
    dups = cnt["up"]["duplicated"]
    assert 0.075 * n <= dups <= 0.125 * n, dups
    assert cnt["up"]["forwarded"] == n + dups == echo.received
    assert len(got) == n + dups
    assert len({k for k, _ in got}) == n  # every one, some twice


def _delayed(n: int, cnt: dict, got: list, echo: Echo) -> None:
    rtts = sorted(r for _, r in got)
    assert len(rtts) == n
    assert rtts[0] >= 2 * 0.040 - 1e-3  # two legs, each >= delay - jitter
    assert rtts[len(rtts) // 2] < 2.0  # loose: a loaded machine


@pytest.mark.parametrize(("impairment", "n", "check"), [
    pytest.param({}, 500, _transparent, id="none is transparent"),
    pytest.param({"loss_up": 0.2, "seed": 1}, 2000, _loss_up_only, id="20 % loss up"),
    pytest.param({"loss": 0.3, "seed": 2}, 2000, _loss_both_ways, id="30 % loss both ways"),
    pytest.param({"dup_up": 0.1, "seed": 3}, 2000, _duplicated_up, id="10 % duplicated up"),
    pytest.param({"delay_ms": 60, "jitter_ms": 20, "seed": 4}, 200, _delayed,
                 id="60 +- 20 ms delay"),
])
def test_impairment_statistics(echo: Echo, impairment: dict, n: int,
                               check: Callable[[int, dict, list, Echo], None]) -> None:
    with NetemRelay([echo.port], **impairment) as relay:
        c = _exchange(relay, n)
        try:
            check(n, relay.counts(), c.got, echo)
        finally:
            c.close()


def test_replies_go_to_the_last_ground_station_address(echo: Echo) -> None:
    with NetemRelay([echo.port]) as relay:
        a, b = Client(relay.listen_ports()[0]), Client(relay.listen_ports()[0])
        a.send(1)
        _poll(lambda: (a.pump(), len(a.got))[1] == 1, 5, "a's echo")
        b.send(2)
        _poll(lambda: (b.pump(), len(b.got))[1] == 1, 5, "b's echo")
        assert len(echo.senders) == 1  # the target saw one peer throughout
        a.close()
        b.close()


def test_blackhole_silences_one_port(echo: Echo) -> None:
    echo2 = Echo()
    try:
        holes = [parse_blackhole("0@0:1e6")]
        with NetemRelay([echo.port, echo2.port], blackholes=holes) as relay:
            c0 = Client(relay.listen_ports()[0])
            for k in range(50):
                c0.send(k)
            c1 = _exchange(relay, 50, offset=1)
            _poll(lambda: relay.counts(0)["up"]["blackholed"] == 50, 5, "port 0 blackholed")
            assert echo.received == 0 and echo2.received == 50 and len(c1.got) == 50
            c0.close()
            c1.close()
        window = [parse_blackhole("0@0.3:0.6")]
        with NetemRelay([echo.port], blackholes=window) as relay:
            c = Client(relay.listen_ports()[0])
            k = 0
            while relay.elapsed_s() < 0.9:
                c.send(k)
                k += 1
                time.sleep(0.005)
            cnt = relay.counts()["up"]
            _poll(lambda: relay.counts()["up"]["received"] == k, 5, "every datagram seen")
            cnt = relay.counts()["up"]
            assert 0 < cnt["blackholed"] < k and cnt["forwarded"] > 0
            c.close()
    finally:
        echo2.close()


def test_bad_arguments_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    from vehicle_sim.netem import main

    for argv, needle in (
        (["--listen-base", "0", "--target-base", "14550", "--count", "5", "--loss", "2"],
         "--loss (up): must be a probability"),
        (["--listen-base", "0", "--target-base", "14550", "--count", "5", "--jitter-ms-down",
          "-1"], "--jitter-ms (down)"),
        (["--listen-base", "0", "--target-base", "14550", "--count", "5", "--blackhole",
          "9@1:2"], "--blackhole: port offset 9"),
        (["--listen-base", "0", "--target-base", "14550", "--count", "5", "--blackhole",
          "0@3:1"], "--blackhole: '0@3:1': T1 must be after T0"),
        (["--listen-base", "0"], "--target-base: give"),
        (["--listen-base", "0", "--target-ports", "1,x"], "--target-ports: not a list"),
        (["--listen-base", "0", "--target-ports", "5", "--host", "not a host"], "--host: "),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {needle}") and err.count("\n") == 1, err


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_cli_relays_and_reports_counts(echo: Echo) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "vehicle_sim.netem", "--listen-base", "0", "--target-ports",
         str(echo.port), "--loss-up", "0.5", "--dup-down", "0.2", "--seed", "7"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_env())
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("READY "), line
        ready = json.loads(line[6:])
        assert ready["target"] == [echo.port] and ready["host"] == "127.0.0.1"
        c = Client(ready["listen"][0])
        for k in range(400):
            c.send(k)
            if k % 50 == 49:
                time.sleep(0.002)
        _poll(lambda: (c.pump(), echo.received)[1] > 100 and len(c.got) >= echo.received,
              10, "echoes through the relay")
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        counts = json.loads(re.search(r"^COUNTS (.*)$", err, re.M).group(1))
        assert counts["up"]["received"] == 400
        assert counts["up"]["dropped"] + counts["up"]["forwarded"] == 400
        assert 140 <= counts["up"]["dropped"] <= 260
        assert counts["down"]["duplicated"] > 0 and counts["down"]["dropped"] == 0
        c.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# --- the ground station through a lossy, slow link ---------------------------------------
# The paper's gains (K_p = K_v = 10) limit-cycle behind a few hundred ms of latency unless
# the object is predicted over the round trip (manipulation.latency_compensation, default).
PAPER_GAINS = "K_p = 10.0\nK_v = 10.0\nK_ptheta = 10.0\nK_vtheta = 10.0\n"
GENTLE_GAINS = "K_p = 2.0\nK_v = 4.0\nK_ptheta = 2.0\nK_vtheta = 4.0\n"


def _config_through(tmp_path: Path, sim_ports: dict, relay_ports: list[int],
                    gentle: bool = True) -> Path:
    """paper.toml with every vessel's and the tracker's connection through the relay
    (and, by default, gentler manipulation gains)."""
    text = PAPER_CONFIG.read_text()
    if gentle:
        assert PAPER_GAINS in text
        text = text.replace(PAPER_GAINS, GENTLE_GAINS)
    names = list(sim_ports["vessels"])
    for i, name in enumerate(names):
        text = re.sub(rf'(\nname = "{name}"\n)',
                      rf'\1connection = "udpout:127.0.0.1:{relay_ports[i]}"\n', text, count=1)
    text = text.replace("tracker_sysid = 100", f'tracker_sysid = 100\ntracker_connection = '
                                               f'"udpout:127.0.0.1:{relay_ports[-1]}"')
    assert text.count("udpout:") == len(names) + 1
    p = tmp_path / "through_netem.toml"
    p.write_text(text)
    return p


@pytest.mark.slow
def test_mission_completes_through_20_percent_loss_and_100ms_delay(tmp_path: Path) -> None:
    """Simulator process + relay (20 % loss and 100 ms delay each way) + ``gcs run`` with the
    paper's gains: the mission succeeds, every boat latched and the object at rest at the
    goal.

    At speedup 1, so 100 ms is 100 ms of the boats' time too (at speedup 2 it would be
    200 ms each way)."""
    from gcs.sim_process import SimulatorProcess

    speedup = 1.0
    with SimulatorProcess(PAPER_CONFIG, speedup=speedup, startup_delay_s=2.0) as sim:
        targets = [*sim.ports["vessels"].values(), sim.ports["tracker"]]
        with NetemRelay(targets, loss=0.2, delay_ms=100, jitter_ms=10, seed=11) as relay:
            conf = _config_through(tmp_path, sim.ports, relay.listen_ports(), gentle=False)
            out = tmp_path / "run"
            proc = subprocess.run(
                [sys.executable, "-m", "gcs", "run", "--config", str(conf), "--speedup",
                 str(speedup), "--out", str(out), "--no-figures", "--no-zenoh"],
                capture_output=True, text=True, cwd=ROOT, env=_env(), timeout=280)
            counts = relay.counts()
    assert proc.returncode in (0, 1), proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary.get("completed", True) is not False
    assert all(summary["engagement"]["latched"]), summary["engagement"]
    m = summary["manipulation"]
    assert m["settle_time_s"] is not None, (summary.get("failure"), proc.stderr[-2000:])
    assert abs(m["final_error"][0]) <= 0.1 and abs(m["final_error"][1]) <= 0.1
    assert abs(m["final_error"][2]) <= 0.05
    assert summary["success"], summary.get("failure")
    # at rest, with the paper's gains: the mission predicts the object over the measured
    # round trip (manipulation.latency_compensation); without, it limit-cycles
    assert m["final_speed_mps"] <= 0.03
    for d in ("up", "down"):  # the link really was that bad
        c = counts[d]
        assert 0.17 <= c["dropped"] / c["received"] <= 0.23, (d, c)
