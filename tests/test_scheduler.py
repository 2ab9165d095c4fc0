"""A scheduler's address (gyrolab.fleet.scheduler): parsed and checked, its peer checked, every fault one line.

Every refusal is an OptionError naming the parameter ``scheduler`` (or
``connect_timeout``), in one line. The peers are on loopback only: a closed
127.0.0.1 port (bound by the test, then closed), socket servers in threads of
the test that speak HTTP, send garbage, a huge length prefix or nothing, and
Dask schedulers in this process (tcp://, and tls:// with certificates that
openssl makes for the test). hypothesis feeds the parser any string, and the
connection strings of every scheme on the closed port.
"""

from __future__ import annotations

import shutil
import socket
import struct
import subprocess
import threading

import dask
import pytest
from distributed import Client, LocalCluster, Security
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gyrolab.errors import GyrolabError, OptionError
from gyrolab.fleet.cluster import close_cluster, run_on
from gyrolab.fleet.scheduler import (
    CONNECT_TIMEOUT,
    SCHEDULER_SCHEMES,
    SchedulerAddress,
    check_connect_timeout,
    connect_scheduler,
    parse_scheduler,
)

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
FLAGS = {"scheduler": "--scheduler", "connect_timeout": "--connect-timeout"}


def _one_line_refusal(exc, parameter="scheduler"):
    """The refusal is one line, names `parameter`, and the command line would say its flag."""
    text = str(exc)
    assert "\n" not in text and "\r" not in text, text
    assert parameter in exc.parameters, (exc.parameters, text)
    assert FLAGS[parameter] in exc.named(FLAGS)
    return text


@pytest.fixture(scope="module")
def closed_port():
    """A 127.0.0.1 port nothing listens on: bound by the OS's choice, then closed."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class _Peer:
    """A TCP server on 127.0.0.1 in a thread that answers every connection with `reply` (bytes), then waits.

    `reply` None: it says nothing; `close` True: it closes after the reply.
    """

    def __init__(self, reply, close=False):
        self.reply, self.close_after = reply, close
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.conns = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            try:
                if self.reply:
                    conn.sendall(self.reply)
                if self.close_after:
                    conn.close()
            except OSError:
                pass

    def shutdown(self):
        self.stop.set()
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.fixture()
def peer():
    made = []

    def make(reply, close=False):
        made.append(_Peer(reply, close))
        return made[-1]

    yield make
    for p in made:
        p.shutdown()


# ---------------------------------------------------------------------------
# the address


@pytest.mark.parametrize("address, parsed", [
    ("tcp://127.0.0.1:8786", ("tcp", "127.0.0.1", 8786)),
    ("127.0.0.1:8786", ("tcp", "127.0.0.1", 8786)),  # no scheme: tcp, as for Dask
    ("TCP://Scheduler-1.example:1", ("tcp", "Scheduler-1.example", 1)),
    ("tls://[::1]:65535", ("tls", "::1", 65535)),
    ("ws://localhost:8786", ("ws", "localhost", 8786)),
    ("wss://node_3.cluster:443", ("wss", "node_3.cluster", 443)),
    ("inproc://10.0.0.5/1234/7", ("inproc", "10.0.0.5/1234/7", None)),
])
def test_the_accepted_forms_parse_to_scheme_host_and_port(address, parsed):
    got = parse_scheduler(address)
    assert tuple(got) == parsed
    # the url Dask is given reads back as the same address
    assert parse_scheduler(got.url) == got


@pytest.mark.parametrize("address, said", [
    ("tpc://127.0.0.1:8786", "did you mean tcp://"),
    ("http://127.0.0.1:8786", "unknown scheme 'http'"),
    ("ucx://127.0.0.1:8786", "UCX"),
    ("tcp://127.0.0.1", "names no port; add one, e.g. tcp://127.0.0.1:8786"),
    ("tcp://127.0.0.1:0", "from 1 to 65535"),
    ("tcp://127.0.0.1:99999", "from 1 to 65535"),
    ("tcp://127.0.0.1:8786x", "from 1 to 65535"),
    ("tcp://:8786", "names no host"),
    ("tcp://::1:8786", "in brackets"),
    ("tcp://[::1:8786", "no closing bracket"),
    ("tcp://[nothost]:8786", "is not an IPv6 address"),
    ("tcp://999.0.0.1:8786", "is not an IPv4 address"),
    ("tcp://bad_-.host!:8786", "is not a host name"),
    ("tcp://127.0.0.1:8786/status", "has a path"),
    ("tcp://user@127.0.0.1:8786", "user name"),
    ("tcp://127.0.0.1 :8786", "a space"),
    ("", "is empty"),
    ("inproc://nonsense", "inproc://IP/PID/N"),
])
def test_a_malformed_address_is_one_line_naming_the_fault_and_the_accepted_forms(address, said):
    with pytest.raises(OptionError) as caught:
        parse_scheduler(address)
    text = _one_line_refusal(caught.value)
    assert said in text, text
    assert text.startswith(f"scheduler {address!r}"), text


def test_an_address_that_is_no_string_is_refused():
    with pytest.raises(OptionError, match="must be an address"):
        parse_scheduler(8786)


@given(st.text(max_size=120))
@SETTINGS
def test_every_string_is_an_address_or_one_option_error(text):
    try:
        got = parse_scheduler(text)
    except OptionError as exc:
        _one_line_refusal(exc)
        return
    assert isinstance(got, SchedulerAddress) and got.scheme in SCHEDULER_SCHEMES
    assert parse_scheduler(got.url) == got


_PARTS = st.text(alphabet=st.characters(codec="utf-8"), max_size=12) | st.sampled_from(
    ["", ":", "[", "]", "::1", "8786", "65536", "-1", "0", "localhost", "127.0.0.1", "/", "?x", "@"])


@given(st.sampled_from([*SCHEDULER_SCHEMES, "", "TCP", "tpc", "ucx", "http"]), _PARTS, _PARTS, _PARTS)
@SETTINGS
def test_every_scheme_host_port_mixture_is_an_address_or_one_option_error(scheme, host, sep, port):
    text = f"{scheme}://{host}{sep}{port}" if scheme else f"{host}{sep}{port}"
    try:
        got = parse_scheduler(text)
    except OptionError as exc:
        _one_line_refusal(exc)
        return
    assert parse_scheduler(got.url) == got


@given(st.sampled_from(["tcp", "tls", "ws", "wss", "TCP", ""]),
       st.text(max_size=8).filter(lambda t: not t[:1].isdigit()))  # no digit after the port: no other port
@settings(SETTINGS, max_examples=40)
def test_every_connection_string_to_a_closed_loopback_port_is_one_option_error(closed_port, scheme, tail):
    # whatever follows the port, the answer is a refusal in one line (the address, the missing certificates,
    # or nothing listening), never another exception
    text = (f"{scheme}://" if scheme else "") + f"127.0.0.1:{closed_port}{tail}"
    with pytest.raises(OptionError) as caught:
        connect_scheduler(text, connect_timeout=2.0)
    _one_line_refusal(caught.value)


# ---------------------------------------------------------------------------
# the connection timeout


@pytest.mark.parametrize("value", [0, -1.0, float("nan"), float("inf"), "5", None, True])
def test_a_connect_timeout_that_is_not_a_positive_number_is_refused(value):
    with pytest.raises(OptionError) as caught:
        check_connect_timeout(value)
    _one_line_refusal(caught.value, "connect_timeout")


def test_the_default_connect_timeout_is_a_command_lines_few_seconds():
    assert 1.0 <= CONNECT_TIMEOUT <= 10.0  # not Dask's 30 s: a command line's user waits for it
    assert check_connect_timeout(2) == 2.0


# ---------------------------------------------------------------------------
# peers that are not a scheduler


@pytest.mark.parametrize("scheme", ["tcp", "ws"])
def test_nothing_listening_is_said_at_once_not_after_the_timeout(closed_port, scheme):
    # a refused connection is final: the message says so (with a timeout of an hour, a wait would hang the test)
    with pytest.raises(OptionError) as caught:
        connect_scheduler(f"{scheme}://127.0.0.1:{closed_port}", connect_timeout=3600)
    assert "nothing listens there" in _one_line_refusal(caught.value)


@pytest.mark.parametrize("reply, close, said", [
    # an HTTP server's answer: its first 8 bytes, read as Dask's length prefix, are 3.5e18 (3 EiB)
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n", False, "an HTTP response, which Dask would read "
                                                                       "as a frame of 3.54e+18 bytes"),
    (b"\xff" * 64, False, "ff ff ff ff ff ff ff ff"),
    (struct.pack("Q", 1 << 30) + b"\0" * 8, False, "a frame of 1.07e+09 bytes"),  # 1 GiB: never allocated
    (b"SSH-2.0-OpenSSH_9.6\r\n", False, "an SSH server's banner"),
    (struct.pack("Q", 24) + b"\x01" * 24, False, "does not decode as Dask's"),  # a small frame of nonsense
    (struct.pack("Q", 40) + b"\0" * 5, True, "announced 40 bytes and closed after 5"),
    (b"", True, "closed the connection without a word"),
])
def test_a_peer_that_is_not_a_dask_scheduler_is_refused_in_one_line(peer, reply, close, said):
    server = peer(reply, close)
    with pytest.raises(OptionError) as caught:
        connect_scheduler(f"tcp://127.0.0.1:{server.port}", connect_timeout=30)
    text = _one_line_refusal(caught.value)
    assert "not a Dask scheduler" in text and said in text, text


def test_a_peer_that_says_nothing_is_refused_when_the_timeout_ends(peer):
    # an HTTP server waits for a request; Dask's client waited for its greeting for ever (issue 22)
    server = peer(None)
    with pytest.raises(OptionError) as caught:
        connect_scheduler(f"tcp://127.0.0.1:{server.port}", connect_timeout=0.5)
    text = _one_line_refusal(caught.value)
    assert "sent nothing more within 0.5 s" in text and "connect_timeout" in text, text
    assert "--connect-timeout" in caught.value.named(FLAGS)


def test_a_websocket_address_of_an_http_server_is_refused_within_the_timeout(peer):
    server = peer(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n", close=True)
    with pytest.raises(OptionError) as caught:
        connect_scheduler(f"ws://127.0.0.1:{server.port}", connect_timeout=1.0)
    assert "no Dask scheduler answered within 1 s" in _one_line_refusal(caught.value)


# ---------------------------------------------------------------------------
# Dask schedulers

#: In-process clusters for the tests: the scheduler's HTTP server on a free port of 127.0.0.1 (and, for tcp:// and
#: tls://, every other port there too: host=LOOPBACK).
LOCAL = {"threads_per_worker": 1, "processes": False, "dashboard_address": None,
         "scheduler_kwargs": {"dashboard_address": "127.0.0.1:0"}, "worker_dashboard_address": "127.0.0.1:0"}
LOOPBACK = "127.0.0.1"


def distributed_default():
    """The default client of this process, or None."""
    try:
        return Client.current(allow_global=True)
    except ValueError:
        return None


@pytest.fixture(scope="module")
def tcp_cluster():
    """A scheduler and one worker in this process, on tcp://127.0.0.1."""
    cluster = LocalCluster(n_workers=1, protocol="tcp", host=LOOPBACK, **LOCAL)
    try:
        yield cluster
    finally:
        cluster.close()


def test_a_scheduler_is_connected_and_runs_a_task(tcp_cluster):
    client = connect_scheduler(tcp_cluster.scheduler_address, connect_timeout=60)
    try:
        assert client.submit(sum, [1, 2, 3]).result(timeout=60) == 6
        assert Client._instances and distributed_default() is not client  # not made the default client
    finally:
        close_cluster(client, None)


def test_a_workers_address_is_refused_naming_its_scheduler(tcp_cluster):
    worker = next(iter(tcp_cluster.scheduler.workers))
    with pytest.raises(OptionError) as caught:
        connect_scheduler(worker, connect_timeout=60)
    text = _one_line_refusal(caught.value)
    assert "is a Dask worker's address, not a scheduler's" in text and tcp_cluster.scheduler_address in text, text


def test_an_inproc_address_of_this_process_is_taken_and_another_refused():
    with LocalCluster(n_workers=1, **LOCAL) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("inproc://")
        client = connect_scheduler(address, connect_timeout=60)
        try:
            assert client.submit(len, "abc").result(timeout=60) == 3
        finally:
            close_cluster(client, None)
    ip, pid, n = address[len("inproc://"):].split("/")
    with pytest.raises(OptionError) as caught:
        connect_scheduler(f"inproc://{ip}/{pid}/{int(n) + 1000}")
    assert "no scheduler of this process listens there" in _one_line_refusal(caught.value)


def test_tls_without_certificates_is_refused_with_how_to_give_them(closed_port):
    with pytest.raises(OptionError) as caught:
        connect_scheduler(f"tls://127.0.0.1:{closed_port}")
    text = _one_line_refusal(caught.value)
    assert "distributed.comm.tls.ca-file" in text and "DASK_DISTRIBUTED__COMM__TLS__CA_FILE" in text, text
    assert "docs/fleets.md" in text


def test_tls_certificate_files_that_do_not_exist_are_one_line(tmp_path, closed_port):
    config = {"distributed.comm.tls.ca-file": str(tmp_path / "no-ca.pem"),
              "distributed.comm.tls.client.cert": str(tmp_path / "no-cert.pem")}
    with dask.config.set(config), pytest.raises(OptionError) as caught:
        connect_scheduler(f"tls://127.0.0.1:{closed_port}")
    assert "Dask's TLS configuration cannot be used" in _one_line_refusal(caught.value)


def test_a_configuration_that_requires_encryption_refuses_tcp(closed_port):
    with dask.config.set({"distributed.comm.require-encryption": True}), pytest.raises(OptionError) as caught:
        connect_scheduler(f"tcp://127.0.0.1:{closed_port}")
    assert "requires encryption" in _one_line_refusal(caught.value)


@pytest.fixture(scope="module")
def certificates(tmp_path_factory):
    """A self-signed certificate and its key (openssl), the cluster's CA and every role's certificate."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the test's TLS certificate")
    folder = tmp_path_factory.mktemp("tls")
    cert, key = folder / "cert.pem", folder / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj",
                    "/CN=dask-internal", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True, timeout=60)
    return {"tls_ca_file": str(cert), **{f"tls_{role}_{kind}": str(path) for role in ("scheduler", "worker", "client")
                                         for kind, path in (("cert", cert), ("key", key))}}


def test_a_tls_scheduler_is_connected_with_certificates_and_tls_against_tcp_is_refused(certificates, tcp_cluster):
    security = Security(require_encryption=True, **certificates)
    with LocalCluster(n_workers=1, protocol="tls", host=LOOPBACK, security=security, **LOCAL) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        client = connect_scheduler(address, connect_timeout=60, security=security)
        try:
            assert client.submit(max, [4, 9, 2]).result(timeout=60) == 9
        finally:
            close_cluster(client, None)
        # the TLS scheduler addressed as tcp://: it waits for a TLS hello, and says nothing
        with pytest.raises(OptionError) as caught:
            connect_scheduler(address.replace("tls://", "tcp://"), connect_timeout=1.0)
        assert "sent nothing more within 1 s" in _one_line_refusal(caught.value)
    # a tcp:// scheduler addressed as tls://: the handshake fails
    tcp = tcp_cluster.scheduler_address.replace("tcp://", "tls://")
    with pytest.raises(OptionError) as caught:
        connect_scheduler(tcp, connect_timeout=30, security=security)
    assert "TLS handshake failed" in _one_line_refusal(caught.value)


def _twice(task):
    return task.value * 2


def test_a_scheduler_lost_while_the_fleet_runs_is_one_line():
    # it was "Timed out trying to connect" with no word of the scheduler, or a traceback from Dask's futures
    from collections import namedtuple

    Task = namedtuple("Task", "name value")
    cluster = LocalCluster(n_workers=1, protocol="tcp", host=LOOPBACK, **LOCAL)
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):  # the client's wait to reconnect
        client = connect_scheduler(cluster.scheduler_address, connect_timeout=30)
    try:
        done = run_on(client, [Task("a", 1), Task("b", 2)], lambda result: None, _twice)
        assert done == {"a": 2, "b": 4}  # run_on on a client that is not the default one
        address = cluster.scheduler_address
        cluster.close()
        with pytest.raises(GyrolabError) as caught:
            run_on(client, [Task("c", 3)], lambda result: None, _twice)
        text = str(caught.value)
        assert "\n" not in text and f"the Dask scheduler at {address} stopped answering" in text, text
    finally:
        close_cluster(client, None)
