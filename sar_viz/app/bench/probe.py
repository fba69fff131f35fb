"""A small client of viser's websocket protocol: what a browser tab sends and receives, scripted.

It speaks what viser 1.x's own browser client speaks (`client/src/WebsocketClientWorker.ts`):
it connects with the subprotocol `viser-v<version>`, sends each message as one msgpack-encoded
binary frame (`{"type": "GuiUpdateMessage", "uuid": ..., "updates": {"value": ...}}`, the same
dict the browser's `msgpack.encode(message)` produces) and decodes the server's frames:
`[8 B msgpack size][8 B compressed size][zstd(msgpack {"messages": [...]})][binary buffers]`.

It keeps the GUI as the server described it (every `Gui*Message` that adds a widget, every
`GuiUpdateMessage`, every `GuiRemoveMessage`), so a test or a benchmark can find a widget by its
label, set it as a user would, and read back what every client is shown.

Used by tests/test_hostile.py and by `python -m sar_viz.app.bench.probe` (the hostile-input figures:
bytes per second an idle client receives, the time 200 Resets take).
"""

from __future__ import annotations

import argparse
import math
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import msgspec
import viser
import websockets.sync.client
import zstandard
from websockets.exceptions import ConnectionClosed

_UNSET = object()


@dataclass
class Widget:
    """One GUI element as a client sees it."""

    uuid: str
    kind: str
    """The message type that created it, e.g. `GuiNumberMessage`."""
    value: Any
    props: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return str(self.props.get("label", ""))

    @property
    def markdown(self) -> str:
        """A markdown element's text (viser sends it as the prop `_markdown`)."""
        return str(self.props.get("_markdown", ""))


@dataclass
class Frame:
    """One decoded server frame."""

    n_bytes: int
    messages: list[dict[str, Any]]
    payload: bytes
    """The decompressed msgpack and the raw binary buffers, for searching what was sent."""


class ViserProbe:
    """One scripted viser client. `connect()` opens it and reads the replayed state."""

    def __init__(self, url: str, *, origin: str | None = None, host_header: str | None = None,
                 extra_headers: dict[str, str] | None = None, timeout_s: float = 10.0) -> None:
        self.url = url.replace("http://", "ws://", 1)
        self.origin = origin
        self.host_header = host_header
        self.extra_headers = dict(extra_headers or {})
        self.timeout_s = timeout_s
        self.widgets: dict[str, Widget] = {}
        self.bytes_received = 0
        self.frames_received = 0
        self.message_types: dict[str, int] = {}
        self._payloads: list[bytes] = []
        self.keep_payloads = True
        self._ws: websockets.sync.client.ClientConnection | None = None
        self._zstd = zstandard.ZstdDecompressor()
        self.replay_done = False
        self.notifications: list[dict[str, Any]] = []
        """Props (title, body, ...) of every notification shown to this client."""

    # -- connection ----------------------------------------------------------------------------

    def connect(self, wait_replay: bool = True) -> ViserProbe:
        uri, sock = self.url, None
        if self.host_header is not None:
            # Another Host than the one dialled: connect to the URL's address, name another.
            parts = urlsplit(self.url)
            sock = socket.create_connection((parts.hostname, parts.port or 80),
                                            timeout=self.timeout_s)
            uri = parts._replace(netloc=self.host_header).geturl()
        try:
            self._ws = websockets.sync.client.connect(
                uri, sock=sock,
                subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")],
                origin=None if self.origin is None else websockets.Origin(self.origin),
                additional_headers=self.extra_headers or None, max_size=None,
                open_timeout=self.timeout_s, compression=None)
        except BaseException:
            if sock is not None:
                sock.close()
            raise
        if wait_replay:
            self.read_until(lambda: self.replay_done, self.timeout_s)
            self.hello()
        return self

    def hello(self) -> None:
        """The camera message a browser sends first: viser registers a client (and runs GUI
        callbacks for it) only once it has one."""
        self.send({"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
                   "position": [0.0, 0.0, 5.0], "fov": 1.0, "near": 0.01, "far": 1000.0,
                   "image_height": 480, "image_width": 640, "look_at": [0.0, 0.0, 0.0],
                   "up_direction": [0.0, 0.0, 1.0]})

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()
            self._ws = None

    def __enter__(self) -> ViserProbe:
        return self if self._ws is not None else self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._ws is None

    # -- sending -------------------------------------------------------------------------------

    def send(self, message: dict[str, Any]) -> None:
        self.send_raw(msgspec.msgpack.encode(message))

    def send_raw(self, data: bytes | str) -> None:
        assert self._ws is not None, "connect() first"
        self._ws.send(data)

    def widget(self, label: str, kind: str | None = None) -> Widget:
        found = [w for w in self.widgets.values()
                 if w.label == label and (kind is None or w.kind == kind)]
        if len(found) != 1:
            raise KeyError(f"{len(found)} widgets labelled {label!r}")
        return found[0]

    def set_value(self, label: str, value: Any) -> None:
        """What the browser does when the user changes the widget `label` to `value`: show it
        at once, and send it."""
        self.set_widget(self.widget(label), value)

    def set_widget(self, widget: Widget, value: Any) -> None:
        if widget.kind != "GuiButtonMessage":
            widget.value = value
        self.send({"type": "GuiUpdateMessage", "uuid": widget.uuid,
                   "updates": {"value": value}})

    def click(self, label: str) -> None:
        self.set_value(label, True)

    # -- receiving -----------------------------------------------------------------------------

    def read_for(self, duration_s: float) -> int:
        """Read frames for `duration_s`; returns the bytes received meanwhile."""
        start = self.bytes_received
        deadline = time.monotonic() + duration_s
        while (left := deadline - time.monotonic()) > 0:
            self._read_one(left)
        return self.bytes_received - start

    def read_until(self, predicate: Any, timeout_s: float | None = None) -> bool:
        deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self._read_one(left)
        return True

    def wait_value(self, label: str, predicate: Any, timeout_s: float | None = None) -> bool:
        return self.read_until(lambda: predicate(self.widget(label).value), timeout_s)

    def markdown_containing(self, text: str) -> Widget | None:
        return next((w for w in self.widgets.values()
                     if w.kind == "GuiMarkdownMessage" and text in w.markdown), None)

    def seen(self, needle: bytes) -> bool:
        """Whether `needle` occurs in anything received so far (decompressed)."""
        return any(needle in p for p in self._payloads)

    def _read_one(self, timeout_s: float) -> None:
        assert self._ws is not None, "connect() first"
        try:
            raw = self._ws.recv(timeout=max(timeout_s, 1e-3))
        except TimeoutError:
            return
        except ConnectionClosed:
            self._ws = None
            raise
        if isinstance(raw, str):  # viser never sends text frames
            raise AssertionError(f"text frame from the server: {raw[:80]!r}")
        frame = decode_frame(raw, self._zstd)
        self.bytes_received += frame.n_bytes
        self.frames_received += 1
        if self.keep_payloads:
            self._payloads.append(frame.payload)
        for message in frame.messages:
            self._apply(message)

    def _apply(self, message: dict[str, Any]) -> None:
        kind = str(message.get("type"))
        self.message_types[kind] = self.message_types.get(kind, 0) + 1
        if kind == "ReplayDoneMessage":
            self.replay_done = True
        elif kind == "GuiUpdateMessage":
            w = self.widgets.get(message["uuid"])
            if w is not None:
                for name, value in message["updates"].items():
                    if name == "value":
                        w.value = value
                    else:
                        w.props[name] = value
        elif kind == "NotificationShowMessage":
            self.notifications.append(dict(message.get("props") or {}))
        elif kind == "GuiRemoveMessage":
            self.widgets.pop(message["uuid"], None)
        elif kind.startswith("Gui") and "uuid" in message and isinstance(
                message.get("props"), dict):
            self.widgets[message["uuid"]] = Widget(message["uuid"], kind,
                                                   message.get("value"), dict(message["props"]))


def decode_frame(raw: bytes, zstd: zstandard.ZstdDecompressor | None = None) -> Frame:
    """One server frame -> its messages (binary buffers left as placeholders)."""
    inner_size = int.from_bytes(raw[0:8], "little")
    compressed_size = int.from_bytes(raw[8:16], "little")
    zstd = zstd or zstandard.ZstdDecompressor()
    inner = zstd.decompress(raw[16:16 + compressed_size], max_output_size=inner_size)
    decoded = msgspec.msgpack.decode(inner)
    return Frame(len(raw), list(decoded["messages"]), inner + raw[16 + compressed_size:])


def _bad_values() -> Iterator[Any]:
    yield from (1e300, float(2**70), -1e308, 2**63, 2**64 - 1, -(2**63), math.nan, math.inf,
                -math.inf, "abc", "1e300", "no", "", "x" * 10_000, None, True, False, [1, 2],
                {"a": 1}, -0.0, 0.5)


BAD_VALUES = tuple(_bad_values())
"""What the hostile-input probe types into widgets: huge / tiny / non-finite numbers, numbers as
text, booleans as text, None, containers, a 10 kB string."""


# -- the hostile-input figures ---------------------------------------------------------------


def idle_bytes_per_s(url: str, seconds: float = 5.0) -> float:
    """Bytes per second a connected client receives from a server nobody touches."""
    with ViserProbe(url).connect() as probe:
        probe.keep_payloads = False
        probe.read_for(1.0)  # let the connect-time traffic settle
        return probe.read_for(seconds) / seconds


def resets_seconds(url: str, n: int = 200, timeout_s: float = 120.0) -> float:
    """Seconds from sending `n` Reset clicks until the server answers a Step after them (the
    status line shows step 1 of the new run): how long the GUI is frozen."""
    with ViserProbe(url).connect() as probe:
        probe.keep_payloads = False
        probe.read_until(lambda: probe.markdown_containing("**Step") is not None)
        status = probe.markdown_containing("**Step")
        assert status is not None, "no Status panel"
        # Each click waits for its effect: Steps that reach one tick together are merged.
        probe.click("Pause")
        probe.click("Reset")
        probe.read_until(lambda: "**Step 0**" in status.markdown, timeout_s)
        probe.click("Step")
        probe.read_until(lambda: "**Step 1**" in status.markdown, timeout_s)
        probe.click("Step")
        if not probe.read_until(lambda: "**Step 2**" in status.markdown, timeout_s):
            raise TimeoutError("the server did not step")
        start = time.monotonic()
        for _ in range(n):
            probe.click("Reset")
        probe.click("Step")
        if not probe.read_until(lambda: "**Step 1**" in status.markdown, timeout_s):
            raise TimeoutError(f"no Step 1 within {timeout_s} s of {n} Resets")
        return time.monotonic() - start


def play_for(url: str, seconds: float) -> None:
    """Play the mission for `seconds`, then pause (fills the live plots' history)."""
    with ViserProbe(url).connect() as probe:
        probe.keep_payloads = False
        probe.click("Play")
        probe.read_for(seconds)
        probe.click("Pause")
        probe.read_for(0.5)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sar_viz.app.bench.probe",
        description="Figures of a running server: idle bytes/s per client, time of n Resets.")
    parser.add_argument("url", help="the URL `sar-viz serve` printed")
    parser.add_argument("--idle-s", type=float, default=5.0, help="idle measurement (5 s)")
    parser.add_argument("--resets", type=int, default=200, help="Resets to send (200)")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions (3)")
    parser.add_argument("--play-s", type=float, default=20.0,
                        help="play this long first, so the plots hold a history (20 s)")
    args = parser.parse_args(argv)
    if args.play_s > 0:
        play_for(args.url, args.play_s)
    idle = sorted(idle_bytes_per_s(args.url, args.idle_s) for _ in range(args.repeat))
    print(f"idle client: {idle[len(idle) // 2]:.0f} B/s (median of {args.repeat}; "
          f"min {idle[0]:.0f}, max {idle[-1]:.0f})")
    resets = sorted(resets_seconds(args.url, args.resets) for _ in range(args.repeat))
    print(f"{args.resets} Resets then Step: {resets[len(resets) // 2]:.2f} s (median of "
          f"{args.repeat}; min {resets[0]:.2f}, max {resets[-1]:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
