"""A page loaded in headless Chromium, seen through the DevTools protocol (stdlib only).

:func:`find_chromium` finds the browser (``$CHROMIUM``, else ``chromium`` or
``chromium-browser`` on PATH; Debian package ``chromium``). :class:`Chromium` starts it
headless with a fresh profile and ``--remote-debugging-port=0``, reads the port it chose
from ``DevToolsActivePort`` in that profile, and talks to its page over a minimal
WebSocket client (RFC 6455 text frames, masked from the client), so no Python package is
needed. :meth:`Chromium.load` opens a URL, waits for the load event and returns what the
page said: console messages (``Runtime.consoleAPICalled``), uncaught exceptions
(``Runtime.exceptionThrown``), browser log entries (``Log.entryAdded``: failed loads,
blocked requests, ...) and every URL requested (``Network.requestWillBeSent``).
"""
from __future__ import annotations

import base64
import json
import os
import shutil
import socket
import struct
import subprocess
import tempfile
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--remote-debugging-port=0", "--remote-debugging-address=127.0.0.1"]


def find_chromium() -> str | None:
    """Path of the Chromium executable, or None."""
    env = os.environ.get("CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return None


class DevToolsError(RuntimeError):
    pass


class WebSocket:
    """A blocking WebSocket client for text messages (enough for DevTools)."""

    def __init__(self, url: str, timeout: float):
        u = urlparse(url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\n"
                           "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                          .encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise DevToolsError("the DevTools socket closed during the handshake")
            head += chunk
        head, self.buffer = head.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise DevToolsError(f"WebSocket handshake refused: {head[:200]!r}")

    def _read(self, n: int) -> bytes:
        while len(self.buffer) < n:
            chunk = self.sock.recv(max(65536, n - len(self.buffer)))
            if not chunk:
                raise DevToolsError("the DevTools socket closed")
            self.buffer += chunk
        out, self.buffer = self.buffer[:n], self.buffer[n:]
        return out

    def _send_frame(self, opcode: int, payload: bytes) -> None:
        n = len(payload)
        head = bytes([0x80 | opcode])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack("!H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack("!Q", n)
        mask = os.urandom(4)
        body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(head + mask + body)

    def send(self, text: str) -> None:
        self._send_frame(0x1, text.encode())

    def recv(self) -> str:
        parts = []
        while True:
            b0, b1 = self._read(2)
            opcode, n = b0 & 0x0F, b1 & 0x7F
            if n == 126:
                n = struct.unpack("!H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack("!Q", self._read(8))[0]
            mask = self._read(4) if b1 & 0x80 else None
            data = self._read(n)
            if mask:
                data = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
            if opcode == 0x8:
                raise DevToolsError("the browser closed the DevTools connection")
            if opcode == 0x9:
                self._send_frame(0xA, data)
                continue
            if opcode in (0x0, 0x1, 0x2):
                parts.append(data)
                if b0 & 0x80:
                    return b"".join(parts).decode("utf-8", "replace")

    def close(self) -> None:
        try:
            self._send_frame(0x8, b"")
        except OSError:
            pass
        self.sock.close()


@dataclass
class PageLoad:
    """What a page said while loading (see the module docstring)."""

    console: list[dict] = field(default_factory=list)     # {"type", "text"}
    exceptions: list[str] = field(default_factory=list)
    log: list[dict] = field(default_factory=list)         # {"level", "source", "text", "url"}
    requests: list[str] = field(default_factory=list)
    result: object = None                                 # the probe's value

    @property
    def errors(self) -> list[str]:
        """Console errors and assertions, uncaught exceptions and error log entries."""
        out = [f"console.{c['type']}: {c['text']}" for c in self.console
               if c["type"] in ("error", "assert")]
        out += [f"exception: {x}" for x in self.exceptions]
        out += [f"log {e['source']} error: {e['text']} {e.get('url', '')}".strip()
                for e in self.log if e["level"] == "error"]
        return out


class Chromium:
    """Headless Chromium with one page, driven over the DevTools protocol."""

    def __init__(self, executable: str, timeout: float = 60.0):
        self.timeout = timeout
        self.profile = tempfile.mkdtemp(prefix="stringfold-chromium-")
        self.proc = subprocess.Popen([executable, *FLAGS, f"--user-data-dir={self.profile}",
                                      "about:blank"], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        self.ws = None
        self.next_id = 0
        self.events: list[dict] = []
        try:
            port = self._port()
            self.ws = WebSocket(self._page_socket(port), timeout)
        except BaseException:
            self.close()
            raise

    def _port(self) -> int:
        path = Path(self.profile) / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise DevToolsError(f"chromium exited with {self.proc.returncode} at start")
            if path.is_file():
                lines = path.read_text().split()
                if lines:
                    return int(lines[0])
            time.sleep(0.05)
        raise DevToolsError(f"chromium wrote no DevToolsActivePort in {self.timeout:g} s")

    def _page_socket(self, port: int) -> str:
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list",
                                            timeout=self.timeout) as r:
                    targets = json.load(r)
            except OSError:
                targets = []
            pages = [t for t in targets if t.get("type") == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
            time.sleep(0.05)
        raise DevToolsError("chromium showed no page target")

    def call(self, method: str, **params):
        """Send one command; returns its result (events read meanwhile are kept)."""
        self.next_id += 1
        me = self.next_id
        self.ws.send(json.dumps({"id": me, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == me:
                if "error" in msg:
                    raise DevToolsError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)

    def wait_for(self, event: str) -> dict:
        for k, msg in enumerate(self.events):
            if msg["method"] == event:
                return self.events.pop(k)
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("method") == event:
                return msg
            if "method" in msg:
                self.events.append(msg)

    def load(self, url: str, probe: str | None = None) -> PageLoad:
        """Open ``url``, wait for its load event (and for every image to decode), evaluate
        the JavaScript expression ``probe`` (its JSON value in ``result``) and return what
        the page said. Raises DevToolsError when the page itself does not load."""
        self.events.clear()
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable")
        self.events.clear()
        nav = self.call("Page.navigate", url=url)
        if nav.get("errorText"):
            raise DevToolsError(f"{url} did not load: {nav['errorText']}")
        self.wait_for("Page.loadEventFired")
        self.call("Runtime.evaluate", awaitPromise=True, expression=(
            "Promise.all([...document.images].map(i => i.decode().catch(() => null)))"))
        out = PageLoad()
        if probe:
            r = self.call("Runtime.evaluate", expression=probe, returnByValue=True,
                          awaitPromise=True)
            if "exceptionDetails" in r:
                raise DevToolsError(f"probe failed: {r['exceptionDetails']}")
            out.result = r["result"].get("value")
        self.call("Runtime.evaluate", expression="0")  # flush the events sent meanwhile
        for msg in self.events:
            m, p = msg["method"], msg.get("params", {})
            if m == "Runtime.consoleAPICalled":
                text = " ".join(str(a.get("value", a.get("description", "")))
                                for a in p.get("args", []))
                out.console.append({"type": p.get("type"), "text": text})
            elif m == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.exceptions.append(d.get("exception", {}).get("description")
                                      or d.get("text", ""))
            elif m == "Log.entryAdded":
                e = p.get("entry", {})
                out.log.append({k: e.get(k, "") for k in ("level", "source", "text", "url")})
            elif m == "Network.requestWillBeSent":
                out.requests.append(p.get("request", {}).get("url", ""))
        return out

    def close(self) -> None:
        if self.ws is not None:
            try:
                self.call("Browser.close")
            except (OSError, DevToolsError, ValueError):
                pass
            self.ws.close()
            self.ws = None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
