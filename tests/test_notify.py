"""The systemd notify protocol against a fake notify socket."""

import os
import socket
import time

from turretd.daemon.notify import LoopHealth, Notifier


def _socket(tmp_path, abstract=False):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    if abstract:
        name = f"@turretd-test-{os.getpid()}"
        s.bind("\0" + name[1:])
    else:
        name = str(tmp_path / "notify")
        s.bind(name)
    s.settimeout(2.0)
    return s, name


def _recv_all(s, n, timeout=3.0):
    out, end = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        try:
            out.append(s.recv(4096).decode())
        except socket.timeout:
            break
    return out


def test_ready_status_stopping(tmp_path):
    s, name = _socket(tmp_path)
    n = Notifier({"NOTIFY_SOCKET": name})
    n.ready("2 axes idle")
    n.status("busy")
    n.stopping()
    assert _recv_all(s, 3) == ["READY=1\nSTATUS=2 axes idle", "STATUS=busy", "STOPPING=1"]
    n.close()
    s.close()


def test_abstract_socket_names_work(tmp_path):
    s, name = _socket(tmp_path, abstract=True)
    n = Notifier({"NOTIFY_SOCKET": name})
    assert n.send("READY=1")
    assert _recv_all(s, 1) == ["READY=1"]
    n.close()
    s.close()


class _Loop:
    cycles = 0


def test_watchdog_is_fed_only_while_the_loop_advances(tmp_path):
    s, name = _socket(tmp_path)
    loop = _Loop()
    n = Notifier({"NOTIFY_SOCKET": name, "WATCHDOG_USEC": "100000"})  # ping every 50 ms
    n.start_watchdog(LoopHealth(loop))
    for _ in range(10):
        loop.cycles += 50
        time.sleep(0.05)
    time.sleep(0.3)  # the loop hangs: no progress
    n.close()
    msgs = []
    s.settimeout(0.05)
    try:
        while True:
            msgs.append(s.recv(4096).decode())
    except socket.timeout:
        pass
    pings = msgs.count("WATCHDOG=1")
    assert 5 <= pings <= 12            # fed while the loop advanced …
    assert pings < 10 + 6              # … and not for the 0.3 s it hung (6 intervals)
    s.close()


def test_without_systemd_nothing_is_sent_and_nothing_fails():
    n = Notifier({})
    assert not n.enabled and n.send("READY=1") is False
    n.start_watchdog(lambda: True)
    n.close()


def test_a_vanished_socket_is_counted_not_raised(tmp_path):
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "gone")})
    assert n.send("READY=1") is False and n.errors == 1
    n.close()
