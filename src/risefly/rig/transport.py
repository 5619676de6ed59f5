"""Byte links to a rig: serial ports (any pyserial URL) and UDP.

:func:`open_link` takes ``udp://host:port`` (the device's address; the host binds an ephemeral
port and sends there) or anything pyserial's ``serial_for_url`` accepts: a device path
(``/dev/ttyUSB0``, a pseudo-terminal ``/dev/pts/N``), ``socket://host:port``, ``rfc2217://...``,
``loop://``. Every link is non-blocking: :meth:`Link.read` returns what has arrived (maybe
nothing), :meth:`Link.wait` blocks up to a timeout for data.

Every network address the CLI takes (``rig emulate --udp``, ``rig run --connect``, ``[rig] connect``,
``montecarlo --scheduler``) goes through :func:`risefly.netaddress.parse_address`: ports 1-65535, and 0 (any free port)
only where a socket is bound; a bad value is one :class:`~risefly.errors.InputError` line (exit code 2).
"""

from __future__ import annotations

import errno
import os
import select
import socket
from pathlib import Path

from risefly.errors import InputError
from risefly.netaddress import parse_address

#: most bytes one read of a link takes (a pty's or a socket's)
READ_MAX = 65536


class Link:
    """A non-blocking byte link (the base class serves any object with a file descriptor)."""

    def __init__(self, fd: int, description: str) -> None:
        self.fd = fd
        self.description = description

    def read(self) -> bytes:
        """Bytes available now (``b""`` if none); raises ``ConnectionError`` when the link is gone."""
        try:
            data = os.read(self.fd, READ_MAX)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EAGAIN:
                return b""
            raise ConnectionError(f"{self.description}: {exc.strerror}") from None
        return data

    def write(self, data: bytes) -> None:
        """Send ``data``; a full output buffer drops it (a stale command is worth nothing)."""
        try:
            os.write(self.fd, data)
        except BlockingIOError:
            pass
        except OSError as exc:
            raise ConnectionError(f"{self.description}: {exc.strerror}") from None

    def wait(self, timeout: float) -> bool:
        """Block until data can be read or ``timeout`` [s] passed; True when readable."""
        r, _, _ = select.select([self.fd], [], [], max(timeout, 0.0))
        return bool(r)

    def close(self) -> None:
        """Close the link."""


class SerialLink(Link):
    """A pyserial port, read and written through its file descriptor when it has one."""

    def __init__(self, url: str, baud: int) -> None:
        import serial

        try:
            self.port = serial.serial_for_url(url, baudrate=baud, timeout=0, write_timeout=0, exclusive=True)
        except (serial.SerialException, ValueError, OSError) as exc:
            hint = "is the device plugged in and the path right (ls /dev/serial/by-id)?"
            raise InputError(f"cannot open {url!r}: {exc}; {hint}") from None
        try:
            fd = self.port.fileno()
        except Exception:  # URL handlers without a descriptor (loop://): go through pyserial
            fd = -1
        super().__init__(fd, url)
        if fd >= 0:
            os.set_blocking(fd, False)

    def read(self) -> bytes:
        """Bytes available now."""
        if self.fd >= 0:
            return super().read()
        return bytes(self.port.read(self.port.in_waiting or 0))

    def write(self, data: bytes) -> None:
        """Send ``data`` (dropped when the output buffer is full)."""
        if self.fd >= 0:
            super().write(data)
        else:
            self.port.write(data)

    def wait(self, timeout: float) -> bool:
        """Block until data arrives or ``timeout`` [s] passed."""
        if self.fd >= 0:
            return super().wait(timeout)
        import time

        end = time.monotonic() + timeout
        while not self.port.in_waiting and time.monotonic() < end:
            time.sleep(0.0002)
        return bool(self.port.in_waiting)

    def close(self) -> None:
        """Close the port."""
        self.port.close()


class UdpLink(Link):
    """One datagram per frame, to and from ``host:port``."""

    def __init__(self, host: str, port: int, bind: tuple[str, int] = ("", 0)) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind)
            self.sock.connect((host, port))
        except OSError as exc:
            self.sock.close()
            raise InputError(f"cannot use udp://{host}:{port}: {exc.strerror}") from None
        self.sock.setblocking(False)
        super().__init__(self.sock.fileno(), f"udp://{host}:{port}")

    def read(self) -> bytes:
        """All datagrams waiting now, concatenated."""
        out = b""
        while True:
            try:
                out += self.sock.recv(READ_MAX)
            except BlockingIOError:
                return out
            except ConnectionRefusedError:
                continue  # an ICMP from a peer that is not up yet: nothing to read
            except OSError as exc:
                raise ConnectionError(f"{self.description}: {exc.strerror}") from None

    def write(self, data: bytes) -> None:
        """Send one datagram (the peer not listening yet is not an error)."""
        try:
            self.sock.send(data)
        except (BlockingIOError, ConnectionRefusedError):
            pass
        except OSError as exc:
            raise ConnectionError(f"{self.description}: {exc.strerror}") from None

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


#: Link URLs that name a network peer -> whether IPv6 works (pyserial's sockets; risefly's UDP links are IPv4).
_NET_SCHEMES = {"udp://": False, "socket://": True, "rfc2217://": True}


def link_address(url: str, what: str, resolve: bool = True) -> tuple[str, int] | None:
    """The host and port of a network link URL (``udp://``, ``socket://``, ``rfc2217://``), checked.

    Parameters
    ----------
    url : str
        A link as ``--connect`` and ``[rig] connect`` take it.
    what : str
        Where it came from, for the message.
    resolve : bool
        Check that the host resolves (see :func:`parse_address`).

    Returns
    -------
    (str, int) or None
        None for a device path or a pyserial URL without a network address (``loop://``).
    """
    for scheme, ipv6 in _NET_SCHEMES.items():
        if url.startswith(scheme):
            example = f"{scheme}127.0.0.1:5600"
            return parse_address(
                url, what, example=example, scheme=scheme, ipv6=ipv6, options=scheme != "udp://", resolve=resolve
            )
    return None


def open_link(url: str, baud: int, what: str = "--connect") -> Link:
    """Open the host's link to a rig.

    Parameters
    ----------
    url : str
        ``udp://host:port``, a device path, or a pyserial URL.
    baud : int
        Baud rate (serial links).
    what : str
        Where ``url`` came from (``--connect`` or ``[rig] connect``), for error messages.

    Returns
    -------
    Link
    """
    if not url:
        raise InputError("no link given: pass --connect DEVICE|URL|udp://host:port (or set [rig] connect)")
    address = link_address(url, what)
    if address is not None and url.startswith("udp://"):
        return UdpLink(*address)
    if "://" not in url and not Path(url).exists():
        raise InputError(
            f"no such port {url!r}: is the device plugged in (ls /dev/serial/by-id), or the emulator running?"
        )
    return SerialLink(url, baud)


def usb_latency_timer(url: str) -> int | None:
    """The FTDI latency timer [ms] of a USB-serial port, or None when it has none (or is not USB).

    Read from ``/sys/bus/usb-serial/devices/<tty>/latency_timer`` (the FTDI default is 16 ms; write 1 to
    it, as root, for a 1 kHz loop).
    """
    try:
        name = Path(os.path.realpath(url)).name
        return int(Path(f"/sys/bus/usb-serial/devices/{name}/latency_timer").read_text().strip())
    except (OSError, ValueError):
        return None
