"""An existing Dask cluster for a fleet: its scheduler's address checked, its answer checked, a client connected.

:func:`parse_scheduler` reads an address (scheme, host, port) and refuses a
malformed one in one line with the forms accepted
(:data:`SCHEDULER_SCHEMES`); :func:`connect_scheduler` refuses ``tls://``
without the client's certificates, then opens a connection of its own and
reads the peer's greeting before Dask's client is made: a Dask scheduler greets
every connection at once with a small frame, so a port where nothing listens,
a peer that says nothing (an HTTP server waiting for its request) or one that
sends what is not Dask's greeting (an HTTP response, whose first 8 bytes Dask
would read as a length of 3 EiB) is refused in one line within
`connect_timeout` seconds (:data:`CONNECT_TIMEOUT`), never a hang or a
traceback of Dask's; so is a Dask process that answers Dask's ``identity``
request as a worker, not a scheduler.
"""

from __future__ import annotations

import asyncio
import difflib
import ipaddress
import math
import re
import socket
import ssl
import struct
import threading
import time
from typing import NamedTuple

from .._lazy import lazy_import
from ..errors import OptionError
from .dasklog import DaskLogs, hold

distributed = lazy_import("distributed")  # deferred: the command line imports the fleet for every run

__all__ = ["CONNECT_TIMEOUT", "DASK_PORT", "SCHEDULER_SCHEMES", "SchedulerAddress", "check_connect_timeout",
           "connect_scheduler", "parse_scheduler"]

#: The schemes a scheduler's address may have (``inproc``: a scheduler in this process only).
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "inproc")
#: Seconds a connection to a scheduler may take, from the address to a client (a command line's wait: a
#: scheduler on a network answers within milliseconds; Dask's own default, 30 s, is for clusters still starting).
CONNECT_TIMEOUT = 5.0
#: The port ``dask scheduler`` listens on by default (named in the message for an address without one).
DASK_PORT = 8786

#: The most bytes a Dask greeting may announce: it is a small dict (compression, Python version, pickle
#: protocol; about 60 bytes); a length beyond this is not Dask's.
_MAX_GREETING = 1 << 16
_ACCEPTED = ("give SCHEME://HOST:PORT, SCHEME one of tcp, tls, ws, wss (inproc://... for a scheduler in this "
             "process), an IPv6 HOST in brackets")
_LABEL = re.compile(r"(?!-)[A-Za-z0-9_-]{1,63}(?<!-)")
_INPROC = re.compile(r"[^/\s]+/[0-9]+/[0-9]+")


class SchedulerAddress(NamedTuple):
    """A scheduler's address, parsed.

    Attributes
    ----------
    scheme : str
        One of :data:`SCHEDULER_SCHEMES`.
    host : str
        A host name or an IP address (an IPv6 address without its brackets); for
        ``inproc``, the location ``IP/PID/N``.
    port : int or None
        The TCP port (None for ``inproc``).
    """

    scheme: str
    host: str
    port: int | None

    @property
    def url(self):
        """The address as Dask takes it (``tcp://host:port``, IPv6 hosts in brackets)."""
        if self.port is None:
            return f"{self.scheme}://{self.host}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"


def _shown(text):
    """A user's string as a message shows it: quoted, escaped (one line), cut to 80 characters."""
    return repr(text if len(text) <= 80 else text[:77] + "...")


def _refuse(address, what, hint=_ACCEPTED):
    return OptionError("scheduler", f"{{@scheduler}} {_shown(address)}: {what}; {hint}")


def _valid_host(host):
    """Whether `host` is an IPv4 address or a host name (RFC 1123 labels; '_' allowed, as some clusters name hosts)."""
    if len(host) > 253 or not host.isascii():
        return False
    labels = host[:-1].split(".") if host.endswith(".") else host.split(".")
    return all(_LABEL.fullmatch(label) for label in labels)


def parse_scheduler(address):
    """Read a scheduler's address: scheme, host and port, checked; refused in one line if malformed.

    Parameters
    ----------
    address : str
        ``SCHEME://HOST:PORT`` with a scheme of :data:`SCHEDULER_SCHEMES`
        (case-blind; none means ``tcp``, as for Dask), HOST a host name, an IPv4
        address or an IPv6 address in brackets, PORT 1 to 65535; or
        ``inproc://IP/PID/N``, a scheduler in this process.

    Returns
    -------
    SchedulerAddress

    Raises
    ------
    OptionError
        Naming the parameter ``scheduler``: what is wrong, and the forms accepted.
    """
    if not isinstance(address, str):
        raise OptionError("scheduler", f"{{@scheduler}} must be an address such as tcp://HOST:PORT, "
                                       f"got {type(address).__name__}")
    if not address.strip():
        raise _refuse(address, "is empty")
    if any(c.isspace() for c in address) or not address.isprintable():
        raise _refuse(address, "holds a space or a control character")
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address  # Dask's default scheme
    scheme = scheme.lower()
    if scheme not in SCHEDULER_SCHEMES:
        if scheme == "ucx":
            raise _refuse(address, "ucx:// needs Dask's UCX extension, which gyrolab does not install",
                          "use tcp:// or tls://")
        guess = difflib.get_close_matches(scheme, SCHEDULER_SCHEMES, n=1)
        shown = _shown(scheme)
        raise _refuse(address, f"unknown scheme {shown}" + (f" (did you mean {guess[0]}://?)" if guess else ""))
    if scheme == "inproc":
        if not _INPROC.fullmatch(rest):
            raise _refuse(address, "an inproc:// address is inproc://IP/PID/N",
                          "take it from the in-process scheduler (cluster.scheduler_address)")
        return SchedulerAddress(scheme, rest, None)
    if any(c in rest for c in "/?#@"):
        raise _refuse(address, "has a path, a query or a user name after the host (Dask's addresses have none)")
    if rest.startswith("["):
        host, bracket, tail = rest[1:].partition("]")
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            raise _refuse(address, f"{_shown(host)} in brackets is not an IPv6 address") from None
        if not bracket:
            raise _refuse(address, "the IPv6 address has no closing bracket")
        if tail and not tail.startswith(":"):
            raise _refuse(address, "the IPv6 address in brackets is followed by something other than :PORT")
        port_text = tail[1:] if tail else None
    else:
        if rest.count(":") > 1:
            raise _refuse(address, "an IPv6 address goes in brackets, e.g. tcp://[::1]:8786")
        host, colon, port_text = rest.partition(":")
        port_text = port_text if colon else None
        if not host:
            raise _refuse(address, "names no host")
        if not _valid_host(host):
            raise _refuse(address, f"{_shown(host)} is not a host name or an IPv4 address")
        if all(part.isdigit() for part in host.split(".")):  # all digits: it must be an IPv4 address
            try:
                ipaddress.IPv4Address(host)
            except ValueError:
                raise _refuse(address, f"{_shown(host)} is not an IPv4 address") from None
    if port_text is None:
        raise _refuse(address, "names no port", f"add one, e.g. {scheme}://{rest}:{DASK_PORT} (Dask's default port)")
    if not (port_text.isascii() and port_text.isdigit()) or not 1 <= int(port_text) <= 65535:
        raise _refuse(address, f"the port {_shown(port_text)} is not a whole number from 1 to 65535")
    return SchedulerAddress(scheme, host, int(port_text))


def check_connect_timeout(connect_timeout):
    """`connect_timeout` [s] as a float, or OptionError unless it is a positive finite number."""
    if isinstance(connect_timeout, bool) or not isinstance(connect_timeout, (int, float)) \
            or not math.isfinite(connect_timeout) or connect_timeout <= 0:
        raise OptionError("connect_timeout", f"{{@connect_timeout}} must be a positive number of seconds, "
                                             f"got {connect_timeout!r}")
    return float(connect_timeout)


def _tls_context(address, security):
    """The client's SSL context for `address` (None unless it needs one); refuses tls:// without certificates."""
    try:
        args = security.get_connection_args("client")
    except (OSError, ssl.SSLError, ValueError) as exc:
        raise _refuse(address.url, f"Dask's TLS configuration cannot be used ({_one_line(exc)})",
                      "check the files that distributed.comm.tls.ca-file, .client.cert and .client.key name") from None
    if args.get("require_encryption") and address.scheme not in ("tls", "wss", "inproc"):
        raise _refuse(address.url, "Dask's configuration requires encryption (distributed.comm.require-encryption)",
                      f"use tls://{address.url.split('://', 1)[1]}, or set it to False")
    context = args.get("ssl_context")
    if address.scheme == "tls" and context is None:
        raise _refuse(address.url, "tls:// needs the client's certificates, and Dask's configuration gives none",
                      "set distributed.comm.tls.ca-file, .client.cert and .client.key (e.g. the variables "
                      "DASK_DISTRIBUTED__COMM__TLS__CA_FILE, __CLIENT__CERT, __CLIENT__KEY, or a Dask configuration "
                      "file in ~/.config/dask/; docs/fleets.md, An existing cluster), or pass a client")
    return context


def _one_line(exc):
    return " ".join(str(exc).split()) or type(exc).__name__


class _Deadline:
    """The seconds left of one connection's budget."""

    def __init__(self, seconds):
        self.seconds = seconds
        self.end = time.monotonic() + seconds

    def left(self):
        return max(0.0, self.end - time.monotonic())


def _resolve(address, deadline):
    """The socket addresses of `address`'s host, looked up within the deadline (a lookup can block for long)."""
    try:
        ipaddress.ip_address(address.host)
    except ValueError:
        pass
    else:  # an IP address: no lookup, nothing to wait for
        try:
            return socket.getaddrinfo(address.host, address.port, type=socket.SOCK_STREAM,
                                      flags=socket.AI_NUMERICHOST)
        except OSError as exc:  # an IPv6 address where the system has no IPv6, say
            raise _refuse(address.url, f"cannot be reached ({getattr(exc, 'strerror', None) or _one_line(exc)})",
                          "check the host") from None
    found = {}

    def lookup():
        try:
            found["infos"] = socket.getaddrinfo(address.host, address.port, type=socket.SOCK_STREAM)
        except (OSError, UnicodeError) as exc:
            found["error"] = exc

    worker = threading.Thread(target=lookup, name="gyrolab-resolve", daemon=True)
    worker.start()
    worker.join(deadline.left())
    if worker.is_alive():
        raise _refuse(address.url, f"looking up the host {address.host!r} took longer than {deadline.seconds:g} s",
                      "check the name, or allow more time with {@connect_timeout}")
    if "error" in found:
        exc = found["error"]
        raise _refuse(address.url, f"the host {address.host!r} is not known "
                                   f"({getattr(exc, 'strerror', None) or _one_line(exc)})", "check the name")
    return found["infos"]


def _open(address, deadline):
    """A connected TCP socket to `address`, or the refusal that says why none could be made."""
    errors = []
    for family, kind, proto, _, where in _resolve(address, deadline):
        sock = socket.socket(family, kind, proto)
        sock.settimeout(max(deadline.left(), 1e-3))
        try:
            sock.connect(where)
            return sock
        except OSError as exc:
            sock.close()
            errors.append(exc)
        if not deadline.left():
            break
    if any(isinstance(e, ConnectionRefusedError) for e in errors):
        raise _refuse(address.url, "nothing listens there (connection refused)",
                      "start the scheduler (dask scheduler prints its address), or check the host and port")
    if not errors or any(isinstance(e, TimeoutError) for e in errors):
        raise _refuse(address.url, f"no answer within {deadline.seconds:g} s (a host that is down, a firewall, or "
                                   "another address?)", "check it, or allow more time with {@connect_timeout}")
    raise _refuse(address.url, f"cannot be reached ({errors[-1].strerror or _one_line(errors[-1])})",
                  "check the host and port")


def _read(sock, n, address, deadline):
    """Exactly `n` bytes from `sock` within the deadline (b'' and what came if the peer closed before)."""
    data = bytearray()
    while len(data) < n:
        sock.settimeout(max(deadline.left(), 1e-3))
        try:
            chunk = sock.recv(n - len(data))
        except TimeoutError:
            raise _refuse(address.url, f"the peer accepted the connection but sent nothing more within "
                                       f"{deadline.seconds:g} s, where a Dask scheduler greets at once: not a Dask "
                                       "scheduler (an HTTP server?), or an overloaded one",
                          "check the address (dask scheduler prints it), or allow more time with "
                          "{@connect_timeout}") from None
        except (ssl.SSLError, OSError) as exc:
            raise _refuse(address.url, f"the connection failed while the peer greeted ({_one_line(exc)})",
                          "check the address (dask scheduler prints it)") from None
        if not chunk:
            return bytes(data), True
        data += chunk
    return bytes(data), False


def _looks_like(data):
    """What bytes that are not Dask's greeting look like, for the message."""
    if data.startswith(b"HTTP/"):
        return "an HTTP response"
    if data.startswith(b"SSH-"):
        return "an SSH server's banner"
    if data[:1] in (b"\x15", b"\x16"):
        return "a TLS record (a tls:// scheduler?)"
    return f"the bytes {data[:8].hex(' ')}"


def _not_dask(address, what):
    return _refuse(address.url, f"the peer is not a Dask scheduler: {what}",
                   "check the address (dask scheduler prints its own)")


def _check_greeting(sock, address, deadline):
    """Read the peer's first frame and refuse it unless it is a Dask greeting (a small dict, length-prefixed)."""
    head, closed = _read(sock, 8, address, deadline)
    if closed:
        what = "it closed the connection without a word" if not head else f"it sent {_looks_like(head)} and closed"
        raise _not_dask(address, what + ", where a Dask scheduler greets every connection")
    (size,) = struct.unpack("Q", head)  # the byte order Dask writes (struct's native one, as in distributed)
    if size > _MAX_GREETING:
        raise _not_dask(address, f"it sent {_looks_like(head)}, which Dask would read as a frame of {size:.3g} bytes "
                                 f"(a greeting is about 60)")
    body, closed = _read(sock, size, address, deadline)
    if closed:
        raise _not_dask(address, f"it announced {size} bytes and closed after {len(body)}")
    try:
        from distributed.protocol.core import loads
        from distributed.protocol.utils import unpack_frames

        greeting = loads(unpack_frames(body), deserialize=False)
    except Exception:  # bytes from the network that Dask cannot decode, whatever its decoder raises
        raise _not_dask(address, "its first frame does not decode as Dask's") from None
    if not isinstance(greeting, dict) or "pickle-protocol" not in greeting:
        raise _not_dask(address, "its first frame is not Dask's greeting")


def _probe(address, deadline, context):
    """Connect as Dask's client will and check that a Dask process greets (TCP, TLS); nothing is sent."""
    sock = _open(address, deadline)
    try:
        if address.scheme == "tls":
            try:
                sock = context.wrap_socket(sock, server_hostname=address.host if context.check_hostname else None)
            except TimeoutError:
                raise _refuse(address.url, f"the TLS handshake took longer than {deadline.seconds:g} s",
                              "allow more time with {@connect_timeout}") from None
            except (ssl.SSLError, OSError) as exc:
                raise _refuse(address.url, f"the TLS handshake failed ({_one_line(exc)})",
                              "check the certificates of Dask's distributed.comm.tls configuration, and that the "
                              "scheduler speaks tls://, not tcp://") from None
        if address.scheme in ("tcp", "tls"):
            _check_greeting(sock, address, deadline)
    finally:
        sock.close()


def _identity(address, security, deadline):
    """The peer's answer to Dask's ``identity`` request, within the deadline; refused if it is not a scheduler's.

    Through Dask's own connection (its handshake included), in an event loop of
    its own on a thread of its own, so that it also works where the caller runs
    one (a notebook). A worker, a nanny: refused, with the scheduler a worker names.
    """
    answer = {}

    async def ask():
        comm = await distributed.comm.connect(address.url, timeout=deadline.left(),
                                              **security.get_connection_args("client"))
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    def run():
        try:
            answer["reply"] = asyncio.run(asyncio.wait_for(ask(), deadline.left()))
        except BaseException as exc:  # said below, in the caller's thread
            answer["error"] = exc

    thread = threading.Thread(target=run, name="gyrolab-scheduler-identity", daemon=True)
    thread.start()
    thread.join(deadline.left() + 1.0)
    error = answer.get("error")
    if thread.is_alive() or isinstance(error, (TimeoutError, asyncio.TimeoutError)) \
            or (isinstance(error, OSError) and "Timed out" in str(error)):
        cause = getattr(error, "__cause__", None)
        said = "" if cause is None or isinstance(cause, (asyncio.CancelledError, TimeoutError)) else \
            re.sub(r"^in <[^>]*>: ", "", _one_line(cause))  # without Dask's "in <its connector object>: "
        raise _refuse(address.url, f"no Dask scheduler answered within {deadline.seconds:g} s"
                      + (f" (the last attempt: {said})" if said else ""),
                      "check the address (dask scheduler prints it), or allow more time with {@connect_timeout}")
    if error is not None:
        raise _not_dask(address, f"the connection failed ({type(error).__name__}: {_one_line(error)})")
    reply = answer["reply"]
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind in ("Worker", "Nanny"):
        named = reply.get("scheduler")
        raise _refuse(address.url, f"is a Dask {kind.lower()}'s address, not a scheduler's",
                      f"give its scheduler's, {named}" if isinstance(named, str) else "give its scheduler's")
    if kind is None:
        raise _not_dask(address, "it did not answer Dask's identity request")


def connect_scheduler(address, *, connect_timeout=CONNECT_TIMEOUT, security=None, log_file=None):
    """A Dask client of the scheduler at `address`, or one line that says why there can be none.

    In this order, each refusal an :class:`gyrolab.errors.OptionError` naming
    ``scheduler``: the address is parsed (:func:`parse_scheduler`);
    ``tls://`` needs the client's certificates (`security`, else Dask's
    configuration ``distributed.comm.tls.*``) and Dask's
    ``distributed.comm.require-encryption`` a ``tls://`` or ``wss://``
    address; a connection is opened and, for ``tcp://`` and ``tls://``, the
    peer's greeting read and checked (a Dask scheduler sends a small frame at
    once); Dask's ``identity`` request is answered, by a scheduler (a worker's
    address is refused, naming its scheduler). All within `connect_timeout`;
    then Dask's client connects, with Dask's own timeout
    (``distributed.comm.timeouts.connect``), which it keeps for reconnecting.

    Parameters
    ----------
    address : str
        The scheduler's address (:func:`parse_scheduler`).
    connect_timeout : float
        Seconds the whole connection may take. [s]
    security : distributed.Security, optional
        The client's TLS settings; default Dask's configuration.
    log_file : str or Path, optional
        Where Dask's messages in this process go (appended) from now until
        :func:`gyrolab.fleet.cluster.close_cluster` closes the client; None:
        nowhere (:class:`gyrolab.fleet.dasklog.DaskLogs`).

    Returns
    -------
    distributed.Client
        Not set as the default client (a notebook's own stays its default).

    Raises
    ------
    OptionError
        The address malformed, no certificates for ``tls://``, nothing
        listening, no answer in time, a peer that is not a Dask scheduler.
    """
    parsed = parse_scheduler(address)
    seconds = check_connect_timeout(connect_timeout)
    client_type = distributed.Client  # Dask imported first: its import (seconds on a busy machine) is not the peer's
    deadline = _Deadline(seconds)
    logs = DaskLogs(log_file).start()  # what Dask logs while it connects (and until close_cluster): not on stderr
    try:
        client = _connect(parsed, deadline, security, client_type)
    except BaseException:
        logs.stop()
        raise
    hold(client, logs)
    return client


def _connect(parsed, deadline, security, client_type):
    """connect_scheduler's checks and its client, in order (see there)."""
    if parsed.scheme == "inproc":
        from distributed.comm.inproc import global_manager

        if global_manager.get_listener_for(parsed.host) is None:
            raise _refuse(parsed.url, "no scheduler of this process listens there (an inproc:// address is "
                                      "reachable only from the process that made it)",
                          "pass that process's client, or give the scheduler's tcp:// address")
    else:
        if security is None:
            security = distributed.Security()
        context = _tls_context(parsed, security)
        _probe(parsed, deadline, context)
        _identity(parsed, security, deadline)
    try:
        # Dask's own timeout (distributed.comm.timeouts.connect), not what is left of connect_timeout: the
        # scheduler has just answered, and the client keeps the timeout for reconnecting during a long fleet
        return client_type(parsed.url, security=security, set_as_default=False)
    except Exception as exc:  # whatever Dask's client raises for the peer's answer: it is said in one line
        if isinstance(exc, (OSError, TimeoutError)):
            raise _refuse(parsed.url, f"Dask's client could not connect after the scheduler answered "
                                      f"({_one_line(exc)})", "check the scheduler, and run again") from None
        raise _refuse(parsed.url, f"the Dask process there did not take a client ({type(exc).__name__}: "
                                  f"{_one_line(exc)})",
                      "give the scheduler's address (the one dask scheduler prints), not a worker's") from None
