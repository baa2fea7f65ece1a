"""Scope.fmu: the live page in a real browser, and its server without one.

In Debian's chromium (headless, driven through the DevTools protocol) the page plots the
closed loop of Fig. 10 (Scenario, HeatingPlant, MultipleModelController from dist/) while
an fmpy master runs it, and the test reads the page's state through its hook
`window.scopeState()`: the series grow, and their latest values are exactly what the master
fed in. A screenshot is written to dist/scope.png.

Without a browser, a raw socket reads the event stream: it carries exactly the samples
recorded (all of them when the master is slower than the frames, the last of each frame
when it is faster, and a late client's backlog holds every sample kept); a second client
and one that never reads do not hold the master up; a bind address other than loopback
without allow_remote, and a port in use, are refused with their reason in the log; the
port is free again after terminate, reset and free; port 0 listens nowhere.
"""

import ctypes as C
import json
import os
import pathlib
import shutil
import socket
import subprocess
import tempfile
import threading
import time
import urllib.request

import numpy as np
import pytest

from conftest import DIST, fmu_path
from fmi2_ctypes import ERROR, OK, Fmu
from slave import Slave

# The Scope's frames and its clients' stalls are timed on the wall clock.
pytestmark = pytest.mark.wall_clock
T = 0.1
CLOSED_LOOP = dict(label=["r", "y", "u", "v", "w1", "w2", "w3", "w4"], unit=["V", "V", "V", "V", "", "", "", ""],
                   plot=[1, 1, 2, 2, 3, 3, 3, 3])


@pytest.fixture(scope="module")
def scope_fmu():
    return fmu_path("Scope")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def scope(fmu_file, port, title="Scope under test", history=None, channels=None, strings=None, booleans=None, step_size=None):
    """An initialised Scope on `port` (fmpy); channels: a dict of lists label, unit, plot."""
    s = Slave(fmu_file, set_inputs=False, initialise=False)
    s.fmu.setInteger([s.vr["port"]], [port])
    s.fmu.setString([s.vr["title"]], [title])
    for name, value in (("history", history), ("step_size", step_size)):
        if value is not None:
            s.fmu.setReal([s.vr[name]], [value])
    for k in range(8):
        for kind in ("label", "unit"):
            if channels:
                s.fmu.setString([s.vr[f"{kind}{k + 1}"]], [channels[kind][k]])
        if channels:
            s.fmu.setInteger([s.vr[f"plot{k + 1}"]], [channels["plot"][k]])
    for name, value in (strings or {}).items():
        s.fmu.setString([s.vr[name]], [value])
    for name, value in (booleans or {}).items():
        s.fmu.setBoolean([s.vr[name]], [value])
    s.fmu.exitInitializationMode()
    return s


def record(s, values, h=T):
    """Feeds the scope one sample at its current time and steps it by h; returns (time, values)."""
    s.fmu.setReal([s.vr[f"in{k + 1}"] for k in range(8)], list(values))
    t = s.t
    s.step(h)
    return t, list(values)


def listening(port):
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
        return True
    except OSError:
        return False


class EventStream:
    """A raw-socket reader of /events in a thread of its own: `rows` by sequence number."""

    def __init__(self, port, read=True, receive_buffer=None):
        self.socket = socket.socket()
        if receive_buffer:
            self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        self.socket.connect(("127.0.0.1", port))
        self.socket.sendall(f"GET /events HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode())
        self.messages = []  # each a list of rows [seq, t, in1..in8]
        self.head = b""
        self.closed = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        if read:
            self.thread.start()

    def _read(self):
        buffer = b""
        while True:
            try:
                chunk = self.socket.recv(65536)
            except OSError:
                break
            if not chunk:
                break
            buffer += chunk
            if not self.head and b"\r\n\r\n" in buffer:
                self.head, buffer = buffer.split(b"\r\n\r\n", 1)
            while self.head and b"\n\n" in buffer:
                event, buffer = buffer.split(b"\n\n", 1)
                data = [line[6:] for line in event.split(b"\n") if line.startswith(b"data: ")]
                if data and not event.startswith(b"retry:"):
                    self.messages.append(json.loads(data[0]))
        self.closed.set()

    def rows(self):
        return [row for message in list(self.messages) for row in message]

    def wait_for(self, seq, timeout=10.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(row[0] == seq for row in self.rows()):
                return
            time.sleep(0.01)
        raise AssertionError(f"sample {seq} did not arrive within {timeout} s; last rows {self.rows()[-3:]}")

    def close(self):
        self.socket.close()


def test_reads_and_writes_in_initialisation_mode_keep_the_server_running(scope_fmu):
    """A master that writes inputs and reads in initialisation mode (solving its initial
    system) does not restart the server: the scope's initialisation reads no inputs, so the
    runtime does not initialise it again. A client connected after the first read stays
    connected through more writes and reads and the end of initialisation, and gets the
    first step's sample."""
    port = free_port()
    s = Slave(scope_fmu, set_inputs=False, initialise=False)
    s.fmu.setInteger([s.vr["port"]], [port])
    s.fmu.getReal([s.vr["in1"]])  # initialises: the server starts
    stream = EventStream(port)
    time.sleep(0.2)
    for k in range(3):
        s.fmu.setReal([s.vr["in1"]], [float(k)])
        s.fmu.getReal([s.vr["in1"]])
    time.sleep(0.2)
    assert not stream.closed.is_set(), "the server restarted and dropped the client"
    s.fmu.exitInitializationMode()
    record(s, [0.5] * 8)
    stream.wait_for(0)
    stream.close()
    s.close()


def test_the_page_and_stream_are_served_and_nothing_else_is_written(scope_fmu):
    port = free_port()
    s = scope(scope_fmu, port)
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/") as response:
        page = response.read().decode()
        assert response.headers["Content-Type"] == "text/html; charset=utf-8"
        assert "default-src 'none'" in response.headers["Content-Security-Policy"]
    # Self-contained: uPlot inlined, no script or style fetched from anywhere.
    assert "https://github.com/leeoniya/uPlot (v1.6.32)" in page and "src=" not in page and "<link" not in page
    assert '"title":"Scope under test"' in page
    request = urllib.request.Request(f"http://127.0.0.1:{port}/", data=b"x", method="POST")
    with pytest.raises(urllib.error.HTTPError) as refused:
        urllib.request.urlopen(request)
    assert refused.value.code == 405 and b"read-only" in refused.value.read()
    with pytest.raises(urllib.error.HTTPError) as missing:
        urllib.request.urlopen(f"http://127.0.0.1:{port}/etc/passwd")
    assert missing.value.code == 404
    s.close()


def test_the_event_stream_carries_exactly_the_recorded_samples_after_decimation(scope_fmu):
    port = free_port()
    s = scope(scope_fmu, port)
    early = EventStream(port)
    time.sleep(0.2)
    recorded = []
    # Slower than the frames (30 a second): every sample is sent, once, in order.
    for k in range(15):
        recorded.append(record(s, [k, -k, 0.1 * k, 1e-7, 2.5e300, -0.0, k / 3, 1.0]))
        time.sleep(0.06)
    early.wait_for(14)
    slow = early.rows()
    assert [row[0] for row in slow] == list(range(15))
    for seq, t, *values in slow:
        assert (t, values) == recorded[seq]
    # Faster than the frames: at most one sample per frame, each exactly as recorded, the
    # last one always.
    started = time.monotonic()
    for k in range(15, 3015):
        recorded.append(record(s, [k, k * 0.5, 1.0 / (k + 1), 0, 0, 0, 0, -k]))
    early.wait_for(3014)
    elapsed = time.monotonic() - started
    fast = early.rows()[15:]
    seqs = [row[0] for row in fast]
    assert seqs == sorted(set(seqs)) and seqs[-1] == 3014
    assert len(fast) <= 30 * elapsed + 2, (len(fast), elapsed)
    assert len(fast) < 3000 / 10, "the fast part is decimated"
    for seq, t, *values in fast:
        assert (t, values) == recorded[seq]
    # A client that joins later gets every sample kept first (history 600 s = 6001 samples).
    late = EventStream(port)
    late.wait_for(3014)
    backlog = late.rows()
    assert [row[0] for row in backlog] == list(range(3015))
    assert [(t, values) for _, t, *values in backlog] == recorded
    for stream in (early, late):
        assert b"Content-Type: text/event-stream" in stream.head
        stream.close()
    s.close()


def test_the_history_is_kept_at_the_masters_step(scope_fmu):
    # history 1 s at step_size 0.01 s: the ring keeps 1 / 0.01 + 1 = 101 samples, so a client
    # that joins after 300 steps of 0.01 s gets samples 199 to 299, as recorded.
    port = free_port()
    s = scope(scope_fmu, port, history=1.0, step_size=0.01)
    recorded = [record(s, [k, 0, 0, 0, 0, 0, 0, -k], h=0.01) for k in range(300)]
    late = EventStream(port)
    late.wait_for(299)
    backlog = late.rows()
    assert [row[0] for row in backlog] == list(range(199, 300))
    assert [(t, values) for _, t, *values in backlog] == recorded[199:]
    late.close()
    s.close()


def test_a_history_too_long_for_its_step_is_refused_naming_both(library):
    # 3600 s at 1e-4 s would be 36,000,001 samples (2.6 GB); the scope keeps at most 10^6.
    port = free_port()
    c, status = library.start(integers={"port": port}, reals={"history": 3600.0, "step_size": 1e-4})
    assert status == ERROR
    assert "history = 3600 s at step_size = 0.0001 s is 36000001 samples, more than the scope keeps (1000000)" in library.log_text()
    assert not listening(port)
    library.lib.fmi2FreeInstance(c)


def test_a_second_client_and_one_that_never_reads_do_not_hold_the_master_up(scope_fmu):
    port = free_port()
    # The longest history: 36001 samples kept; with values of 17 digits a backlog of about
    # 7 MB, more than the largest send buffer of the kernel (net.ipv4.tcp_wmem, 4 MiB).
    s = scope(scope_fmu, port, history=3600.0)
    reader = EventStream(port)
    long_values = lambda k: [k, k / 7, 1 / (k + 3), k / 11, k / 13, k / 17, k / 19, k / 23]
    for k in range(36001):
        record(s, long_values(k))
    # It asks for the stream and never reads (a 4 KiB receive window): its backlog fills the
    # server's send buffer, the write times out, and the server drops it.
    stalled = EventStream(port, read=False, receive_buffer=4096)
    half_open = socket.create_connection(("127.0.0.1", port))  # sends no request at all
    second = EventStream(port)
    started = time.monotonic()
    for k in range(36001, 36001 + 3000):
        record(s, long_values(k))
        time.sleep(0.001)
    stepped = time.monotonic() - started
    reader.wait_for(39000)
    second.wait_for(39000)
    assert reader.rows()[-1][2:] == long_values(39000) and second.rows()[-1][2:] == long_values(39000)
    # The reading clients got frames all through the stall, not only at the end.
    frames = len(reader.messages)
    assert frames >= 10 * stepped, (frames, stepped)
    # The server dropped the client that never reads: its socket ends while the scope runs.
    stalled.thread.start()
    assert stalled.closed.wait(15), "the stalled client was not dropped"
    assert sum(map(len, stalled.messages)) < 36001, "it cannot have received the whole backlog"
    for stream in (reader, second, stalled):
        stream.close()
    half_open.close()
    s.close()


class Library(Fmu):
    """The C ABI through ctypes, with the logged messages, plus Integer and String setters."""

    def __init__(self, fmu_file):
        super().__init__(fmu_file)
        self.lib.fmi2SetInteger.argtypes = [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_int)]
        self.lib.fmi2SetString.argtypes = [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_char_p)]
        self.lib.fmi2SetInteger.restype = self.lib.fmi2SetString.restype = C.c_int

    def start(self, integers=None, strings=None, booleans=None, reals=None):
        """An instance in initialisation mode with the parameters set; returns it and the
        status of fmi2ExitInitializationMode."""
        c = self.instantiate()
        assert self.lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
        assert self.lib.fmi2EnterInitializationMode(c) == OK
        for name, value in (reals or {}).items():
            assert self.set_real(c, name, value) == OK
        for name, value in (integers or {}).items():
            assert self.lib.fmi2SetInteger(c, C.byref(C.c_uint(self.vr[name])), 1, C.byref(C.c_int(value))) == OK
        for name, value in (strings or {}).items():
            assert self.lib.fmi2SetString(c, C.byref(C.c_uint(self.vr[name])), 1, C.byref(C.c_char_p(value.encode()))) == OK
        for name, value in (booleans or {}).items():
            assert self.set_boolean(c, name, value) == OK
        return c, self.lib.fmi2ExitInitializationMode(c)


@pytest.fixture
def library(scope_fmu):
    loaded = Library(scope_fmu)
    yield loaded
    loaded.close()


def test_a_bind_address_other_than_loopback_is_refused_unless_allow_remote(library):
    port = free_port()
    c, status = library.start(integers={"port": port}, strings={"bind_address": "0.0.0.0"})
    assert status == ERROR
    assert "bind_address 0.0.0.0 is not a loopback address" in library.log_text() and "allow_remote" in library.log_text()
    assert not listening(port)
    library.lib.fmi2FreeInstance(c)
    c, status = library.start(integers={"port": port}, strings={"bind_address": "localhost"})
    assert status == ERROR and 'bind_address "localhost" is not an IP address' in library.log_text()
    library.lib.fmi2FreeInstance(c)
    # Allowed: it listens on every interface (reached here through loopback only).
    c, status = library.start(integers={"port": port}, strings={"bind_address": "0.0.0.0"}, booleans={"allow_remote": True})
    assert status == OK, library.log_text()
    assert listening(port)
    library.lib.fmi2FreeInstance(c)
    # IPv6 loopback needs nothing.
    c, status = library.start(integers={"port": port}, strings={"bind_address": "::1"})
    assert status == OK, library.log_text()
    with socket.create_connection(("::1", port), timeout=1):
        pass
    library.lib.fmi2FreeInstance(c)


def test_a_port_in_use_is_refused_naming_it(library):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        c, status = library.start(integers={"port": port})
        assert status == ERROR
        assert f"port {port} on 127.0.0.1 is in use" in library.log_text(), library.log_text()
        library.lib.fmi2FreeInstance(c)


def bindable(port):
    """Whether a server (SO_REUSEADDR, as every server sets) can listen on the port now."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
            return True
        except OSError:
            return False


@pytest.mark.parametrize("ending", ["fmi2FreeInstance", "fmi2Terminate", "fmi2Reset"])
def test_the_port_is_free_again_when_the_scope_ends(library, ending):
    port = free_port()
    c, status = library.start(integers={"port": port})
    assert status == OK, library.log_text()
    assert not bindable(port)
    streams = [EventStream(port), EventStream(port)]  # open connections at the end
    time.sleep(0.2)
    if ending == "fmi2FreeInstance":
        library.lib.fmi2FreeInstance(c)
    else:
        assert getattr(library.lib, ending)(c) == OK
    # At once: the call returns after the port is closed and the clients are let go.
    assert not listening(port) and bindable(port)
    for stream in streams:
        assert stream.closed.wait(2)
        stream.close()
    # And another scope can take it.
    again, status = library.start(integers={"port": port})
    assert status == OK, library.log_text()
    library.lib.fmi2FreeInstance(again)
    if ending != "fmi2FreeInstance":
        library.lib.fmi2FreeInstance(c)


def listening_sockets_of_this_process():
    """The inodes of this process's sockets that listen (state 0A in /proc/net/tcp{,6})."""
    ours = set()
    for fd in pathlib.Path("/proc/self/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            ours.add(target[8:-1])
    listening_inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in pathlib.Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A":
                listening_inodes.add(fields[9])
    return ours & listening_inodes


def test_port_zero_listens_nowhere_and_records_nothing(scope_fmu):
    before = listening_sockets_of_this_process()
    s = Slave(scope_fmu, set_inputs=False)  # every parameter at its default: port 0
    for k in range(100):
        record(s, [k] * 8)
    assert listening_sockets_of_this_process() == before
    s.close()


# ---- the browser ---------------------------------------------------------------------------

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--hide-scrollbars", "--window-size=1280,1000", "--remote-debugging-port=0"]


def chromium_binary():
    binary = shutil.which("chromium")
    if not binary:
        message = "Debian's chromium is missing (cargo xtask test installs it)"
        if os.environ.get("CI") == "true":
            pytest.fail(message + " under CI=true")
        pytest.skip(message)
    return binary


class Browser:
    """Headless chromium on one page, driven through the DevTools protocol."""

    def __init__(self, url):
        import websocket

        self.profile = tempfile.TemporaryDirectory()
        # In a session of its own, so that close() ends chromium's helper processes with it.
        self.process = subprocess.Popen([chromium_binary(), *CHROMIUM_FLAGS, f"--user-data-dir={self.profile.name}", url],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        active = pathlib.Path(self.profile.name) / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not (active.exists() and active.read_text().strip()) and time.monotonic() < deadline:
            time.sleep(0.05)
        devtools_port = int(active.read_text().split()[0])
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{devtools_port}/json/list"))
        page = next(t for t in targets if t["type"] == "page")
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=30, suppress_origin=True)
        self.next_id = 0

    def call(self, method, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            reply = json.loads(self.ws.recv())
            if reply.get("id") == self.next_id:
                assert "error" not in reply, reply
                return reply["result"]

    def evaluate(self, expression):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        assert "exceptionDetails" not in result, result
        return result["result"].get("value")

    def state(self):
        return self.evaluate("window.scopeState ? window.scopeState() : null")

    def wait(self, condition, what, timeout=20.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            state = self.state()
            if state and condition(state):
                return state
            time.sleep(0.05)
        raise AssertionError(f"the page did not show {what} within {timeout} s: {self.state()}")

    def screenshot(self, path):
        import base64

        path.write_bytes(base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"]))

    def close(self):
        """Ends chromium and every helper of its session, then removes its profile. A helper
        still exiting may write into the profile after chromium itself has gone (a CI run
        once failed on "Directory not empty: 'Default'"), so the removal is tried again
        for a few seconds."""
        import signal
        self.ws.close()
        for ending in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.process.pid, ending)
            except ProcessLookupError:
                break
            if ending == signal.SIGTERM:
                self.process.wait(10)
        for _ in range(50):
            try:
                shutil.rmtree(self.profile.name)
                break
            except FileNotFoundError:
                break
            except OSError:
                time.sleep(0.1)
        self.profile.cleanup()


class ClosedLoop:
    """Fig. 10 in fmpy: Scenario gives r and v, the multiple-model controller reads r, y, v
    and gives u and its weights, the heating plant gives y; the scope gets r, y, u, v, w1..w4."""

    def __init__(self, port):
        self.scenario = Slave(fmu_path("Scenario"), set_inputs=False)
        self.plant = Slave(fmu_path("HeatingPlant"), start_u=0.8, start_v=4.0)
        r, v = self.scenario.get("r", "v")
        self.controller = Slave(fmu_path("MultipleModelController"), set_inputs=False, initialise=False)
        self.controller.set(r=r, y=self.plant.get("y")[0], v=v, u_start=0.8)
        self.controller.fmu.exitInitializationMode()
        self.scope = scope(fmu_path("Scope"), port, title="Fig. 10 closed loop (fmpy)", channels=CLOSED_LOOP)
        self.k = 0
        self.fed = None

    def run(self, steps, pause=0.0):
        for _ in range(steps):
            r, v = self.scenario.get("r", "v")
            y = self.plant.get("y")[0]
            self.controller.set(r=r, y=y, v=v)
            u, *weights = self.controller.get("u", "w1", "w2", "w3", "w4")
            self.plant.set(u=u, v=v)
            self.fed = (self.scope.t, [r, y, u, v, *weights])
            record(self.scope, self.fed[1])
            for slave in (self.controller, self.plant, self.scenario):
                slave.step(T)
            self.k += 1
            time.sleep(pause)

    def close(self):
        for slave in (self.scope, self.controller, self.plant, self.scenario):
            slave.close()


def test_chromium_plots_the_closed_loop_live_with_the_values_the_master_fed(scope_fmu):
    chromium_binary()
    port = free_port()
    loop = ClosedLoop(port)
    browser = Browser(f"http://127.0.0.1:{port}/")
    try:
        browser.wait(lambda s: s["connected"], "a connected stream")
        previous = None
        for part in range(3):
            # 1000 samples (100 s of the scenario) at about 2 ms each: about 70 frames.
            loop.run(1000, pause=0.002)
            t, values = loop.fed
            state = browser.wait(lambda s: s["time"] == t and s["drawn"] == s["rows"], f"t = {t} drawn")
            assert state["plots"] == 3 and [c["label"] for c in state["series"]] == CLOSED_LOOP["label"]
            assert [c["latest"] for c in state["series"]] == values, "exactly the values fed in"
            assert all(c["length"] == state["rows"] for c in state["series"])
            if previous is not None:
                assert state["rows"] > previous["rows"], "the series grow"
            previous = state
        assert 3 * 30 < previous["rows"] < 3000, "decimated to frames, about 30 a second"
        # The CSV download holds the same rows; its last line is what was fed last.
        lines = browser.evaluate("window.scopeCsv()").strip().split("\n")
        assert lines[0] == "time,r (V),y (V),u (V),v (V),w1,w2,w3,w4" and len(lines) == previous["rows"] + 1
        assert [float(x) for x in lines[-1].split(",")] == [t, *values]
        browser.screenshot(DIST / "scope.png")
        # Ending the run ends the stream; the page keeps what it holds.
        loop.close()
        state = browser.wait(lambda s: not s["connected"], "the end of the stream")
        assert state["rows"] == previous["rows"]
    finally:
        browser.close()
    assert (DIST / "scope.png").stat().st_size > 20_000


def test_the_fmpy_example_feeds_the_scope_the_loop_it_runs_unchanged():
    """examples/closed_loop.py --scope: the stream carries r, y, u, v and the weights of the
    same loop as without the scope (the scope changes nothing in it)."""
    import sys

    from conftest import ROOT

    sys.path.insert(0, str(ROOT / "examples"))
    import closed_loop

    port = free_port()
    rows = run_example([sys.executable, str(ROOT / "examples" / "closed_loop.py"), "--dist", str(DIST),
                        "--scope", str(port), "--scope-speed", "100"], port, 2999)
    reference = closed_loop.run(DIST, "MultipleModelController", None, closed_loop.SCENARIOS["fig10"])  # t, r, v, y, u
    for seq, t, r, y, u, v, *weights in rows:
        assert (t, r, v, y, u) == tuple(reference[seq]), seq
        assert abs(sum(weights) - 1.0) < 1e-12, "the validity weights of the controller"


@pytest.mark.parametrize("example", ["closed_loop.py", "real_time_loop.py"])
def test_an_fmpy_example_on_a_port_in_use_exits_with_the_scopes_message(example):
    """--scope on a port another socket holds: exit status 1, the scope's message naming the
    port, and no Python traceback."""
    import sys

    from conftest import ROOT

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run([sys.executable, str(ROOT / "examples" / example), "--dist", str(DIST), "--scope", str(port)],
                              capture_output=True, text=True, timeout=120)
    output = done.stdout + done.stderr
    assert done.returncode == 1, output
    assert f"port {port} on 127.0.0.1 is in use" in output, output
    assert f"Scope.fmu did not start on port {port}" in done.stderr, output
    assert "Traceback" not in output, output


def run_example(command, port, last, cwd=None):
    """Runs an example with --scope PORT; returns the rows its scope streamed, up to `last`:
    the backlog (every sample up to the last frame before the reader arrived), then one per
    frame, the last sample at the end."""
    example = subprocess.Popen(command, cwd=cwd, stdout=subprocess.PIPE, text=True)
    try:
        line = example.stdout.readline()
        assert line.startswith(f"watch the loop at http://127.0.0.1:{port}/"), line
        stream = EventStream(port)
        stream.wait_for(last, timeout=60)
        assert example.wait(60) == 0
    finally:
        example.kill()
    stream.close()
    rows = stream.rows()
    seqs = [row[0] for row in rows]
    assert seqs == sorted(set(seqs)) and seqs[-1] == last
    return rows


def test_the_rust_example_feeds_the_scope_the_loop_fmpy_runs():
    import sys

    from conftest import ROOT

    sys.path.insert(0, str(ROOT / "examples"))
    import closed_loop

    port = free_port()
    rows = run_example(["cargo", "run", "--release", "--quiet", "-p", "closed-loop", "--", "--dist", str(DIST), "--scope", str(port),
                        "--scope-speed", "100"], port, 2999, cwd=ROOT)
    reference = closed_loop.run(DIST, "MultipleModelController", None, closed_loop.SCENARIOS["fig10"])  # t, r, v, y, u
    for seq, t, r, y, u, v, *weights in rows:
        assert (t, r, v) == tuple(reference[seq, :3]), seq
        # The two masters agree to 1e-9 (README).
        assert abs(y - reference[seq, 3]) < 1e-9 and abs(u - reference[seq, 4]) < 1e-9, seq
        assert abs(sum(weights) - 1.0) < 1e-12


def test_the_fmpy_real_time_example_shows_lateness_and_overruns(tmp_path):
    import sys

    from conftest import ROOT

    port = free_port()
    rows = run_example([sys.executable, str(ROOT / "examples" / "real_time_loop.py"), "--dist", str(DIST), "--out", str(tmp_path),
                        "--real-time-factor", "20", "--stop-time", "20", "--scope", str(port)], port, 199)
    logged = np.loadtxt(tmp_path / "loop.csv", delimiter=",", skiprows=1)  # t, r, fan_setting, v, y, u, w1..w4, lateness, overruns
    for seq, t, r, y, u, v, lateness_ms, overruns, *hidden in rows:
        row = logged[seq]
        assert (t, r, v, y, u, overruns) == (row[0], row[1], row[3], row[4], row[5], row[11])
        assert lateness_ms == 1e3 * row[10]
