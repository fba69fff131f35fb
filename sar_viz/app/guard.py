"""What the network may do to the app: who may connect, what a client may send.

Three checks sit between viser's websocket server and the app, each where its input enters:

- `OriginPolicy` (every HTTP request: the page, its assets, the websocket upgrade): the `Host`
  header must name this server, and an `Origin` header, when a browser sends one, must be this
  server's own origin (or one given with `--allow-origin`); anything else gets 403. A page from
  another origin open in the same browser cannot drive or read the mission, and DNS rebinding
  (a foreign name resolving to 127.0.0.1) fails on `Host`. Optionally a token is required too:
  the first segment of every path (`http://host:port/<token>/`, the printed URL), so the page,
  and the websocket URL viser's client derives from the page's address, carry it; never a
  cookie, which a browser would send to every other port of the host.
- `frame_problem` (every websocket frame a client sends): only the messages the app uses
  (`ViewerCameraMessage`, `GuiUpdateMessage`, `SceneNodeClickMessage`), well formed, reach
  viser; everything else is dropped before viser decodes it (viser would raise on malformed
  frames, print tracebacks, and acts on messages such as `ShareUrlRequest`, which opens a
  public tunnel to this server).
- `check_gui_value` (every GUI update): the value is checked against the widget's own type and
  range before viser stores and broadcasts it (viser casts whatever arrives with the widget
  value's type: `int(1e300)`, `bool("no")`, `float("nan")`, and stores and re-broadcasts that
  to every client, so one message could break every later connection).

viser 1.x offers no hook for any of these: its `process_request` and connection handler are
closures inside `WebsockServer._background_worker`, and its GUI update handler is registered at
construction. `start_guarded_server` therefore wraps websockets' `serve()` only while it
constructs the `ViserServer` (under a lock; the wrapper is removed right after), and swaps the
GUI update handler it registered. Both steps verify they took effect and refuse to start
otherwise (fail closed), so a viser release that moves these internals is caught at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hmac
import http
import io
import ipaddress
import logging
import math
import re
import secrets
import socket
import sys
import threading
import time
from collections import Counter
from collections.abc import Awaitable, Callable, Mapping, Sequence
from typing import Any
from urllib.parse import urlsplit

import msgspec
import viser
import websockets.asyncio.server as ws_server
from viser import _messages as viser_messages
from websockets.http11 import Request, Response

UPLOAD_PART_BYTES = 512 * 1024
"""viser's browser client sends an upload in parts of this size (`UploadButton.tsx`)."""
MAX_UPLOAD_BYTES = 256 * 1024
"""Largest file a client may upload (`Open scenario`: a scenario file is a few kB): one part."""
MAX_OPEN_UPLOADS = 2
"""Uploads one connection may have started and not finished."""
MAX_FRAME_BYTES = UPLOAD_PART_BYTES + 4096
"""Largest websocket frame a client may send. Camera poses and GUI values are well under 1 kB;
one upload part (with its envelope) is the largest frame a browser sends, so a file over
`MAX_UPLOAD_BYTES` reaches the guard and is refused with a message instead of closing the
connection. viser's own limit (50 MB) is for large uploads and renders, which the app does
not take."""
MAX_TEXT_CHARS = 1000
"""Longest text a text widget accepts."""
JS_SAFE_INT = 2**53 - 1
"""Integers beyond this lose precision in the browser (JavaScript numbers are doubles); an
integer widget without its own bounds is held to +-JS_SAFE_INT."""
NOTIFY_INTERVAL_S = 1.0
"""At most one "input not accepted" notification per client per second."""
ECHO_WINDOW_S = 2.0
"""After correcting a client's widget, its next updates to that widget within this time are
echoed too: a correction still in flight would otherwise overwrite the newer value the
client shows, and the client would be left showing a value not in effect."""
TOKEN_CHARS = re.compile(r"[A-Za-z0-9_-]+")
"""What a token may hold: it is a path segment of the URL, sent as it is (`new_token` makes
them from these)."""

# -- where the server listens -----------------------------------------------------------------


def resolve_listen_host(host: str) -> list[str]:
    """The addresses `host` binds, as asyncio will bind them; ValueError (one line) when it
    cannot be bound here (unknown name, not an address of this machine)."""
    if host.strip() in ("", "*"):
        return ["0.0.0.0", "::"]
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise ValueError(f"--host {host!r}: cannot resolve it ({exc})") from None
    addresses = list(dict.fromkeys(str(info[4][0]) for info in infos))
    for family, address in {(info[0], str(info[4][0])) for info in infos}:
        try:
            with socket.socket(family, socket.SOCK_STREAM) as s:
                s.bind((address, 0))
        except OSError as exc:
            raise ValueError(f"--host {host!r}: cannot listen on {address} "
                             f"({exc.strerror or exc})") from None
    return addresses


def is_all_interfaces(host: str) -> bool:
    """Whether `host` means every interface: "", "*", 0.0.0.0, ::, "0", "::0", ..."""
    return any(ip.is_unspecified for ip in _bound_ips(host))


def _bound_ips(host: str) -> list[ipaddress.IPv4Address | ipaddress.IPv6Address]:
    if host.strip() in ("", "*"):
        return [ipaddress.IPv4Address("0.0.0.0"), ipaddress.IPv6Address("::")]
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError):
        return []
    return [ip for ip in (_ip(str(info[4][0])) for info in infos) if ip is not None]


def browse_url(host: str, port: int, token: str | None = None) -> str:
    """The URL to open for a server listening on `host`. An all-interfaces bind is shown as the
    loopback address of its family (the URL works on this machine), never as http://0:PORT."""
    shown = host
    ips = _bound_ips(host)
    if any(ip.is_unspecified for ip in ips):
        shown = "127.0.0.1" if any(ip.version == 4 for ip in ips) else "::1"
    ip = _ip(shown)
    if ip is not None and ip.version == 6:
        shown = f"[{ip}]"
    path = f"/{token}/" if token else ""
    return f"http://{shown}:{port}{path}"


def _ip(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        ip = ipaddress.ip_address(text.split("%", 1)[0])
    except ValueError:
        return None
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        return ip.ipv4_mapped
    return ip


def _normal_host(text: str) -> str:
    ip = _ip(text)
    return str(ip) if ip is not None else text.lower().rstrip(".")


# -- same origin --------------------------------------------------------------------------------


def parse_authority(text: str) -> tuple[str, int | None] | None:
    """`host[:port]` of a Host header (IPv6 in brackets) -> (normalized host, port or None)."""
    text = text.strip()
    if not text or any(c in text for c in "/@?#\\ \t"):
        return None
    if text.startswith("["):
        end = text.find("]")
        if end < 0 or _ip(text[1:end]) is None:
            return None
        host, rest = text[1:end], text[end + 1:]
    elif text.count(":") > 1:
        return None
    else:
        host, _, port_text = text.partition(":")
        rest = f":{port_text}" if ":" in text else ""
    if rest and not (rest.startswith(":") and rest[1:].isdigit() and len(rest) <= 6):
        return None
    port = int(rest[1:]) if rest else None
    if port is not None and not 0 < port < 65536:
        return None
    return (_normal_host(host), port) if host else None


def parse_origin(text: str) -> tuple[str, str, int] | None:
    """`scheme://host[:port]` -> (scheme, normalized host, port); None for "null" or junk."""
    try:
        parts = urlsplit(text.strip())
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in ("http", "https") or not parts.hostname or parts.path not in ("", "/") \
            or parts.query or parts.fragment or parts.username or parts.password:
        return None
    return parts.scheme, _normal_host(parts.hostname), port or (443 if parts.scheme == "https"
                                                                else 80)


@dataclasses.dataclass(frozen=True)
class OriginPolicy:
    """Which requests reach the server (the page, its assets and the websocket alike)."""

    bind_host: str
    """`--host` as given: a specific name or address is a name this server answers to."""
    allow_origins: tuple[str, ...] = ()
    """`--allow-origin` values (`http://host:port`): origins, and their host:port as Host, that
    are accepted besides the server's own (e.g. an SSH tunnel's local end, a reverse proxy)."""
    token: str | None = None
    """When set, a request's path must also start with `/<token>` (the printed URL's path);
    `strip_token` gives viser the path without it."""
    _extra: tuple[tuple[str, str, int], ...] = dataclasses.field(
        init=False, repr=False, compare=False, default=())
    """`allow_origins` parsed."""
    _own_names: frozenset[str] = dataclasses.field(init=False, repr=False, compare=False,
                                                   default=frozenset())
    """Names of this server besides the address a connection arrives at."""

    def __post_init__(self) -> None:
        if self.token is not None and not TOKEN_CHARS.fullmatch(self.token):
            raise ValueError("the token must be letters, digits, '-' and '_' (it is part of "
                             "the URL's path)")
        extra = []
        for origin in self.allow_origins:
            parsed = parse_origin(origin)
            if parsed is None:
                raise ValueError(f"--allow-origin {origin!r}: expected scheme://host[:port], "
                                 "e.g. http://localhost:9000")
            extra.append(parsed)
        # Resolved once: a request must not cost a name lookup.
        own = {socket.gethostname().lower()} if is_all_interfaces(self.bind_host) else {
            _normal_host(self.bind_host)}
        object.__setattr__(self, "_extra", tuple(extra))
        object.__setattr__(self, "_own_names", frozenset(own))

    def names_for(self, local_ip: str) -> set[str]:
        """Host names that mean this server, for a connection that arrived at `local_ip`."""
        names = {_normal_host(local_ip), *self._own_names}
        ip = _ip(local_ip)
        if ip is not None and ip.is_loopback:
            names |= {"localhost", "127.0.0.1", "::1"}
        return names

    def refusal(self, request: Request, local_address: Any) -> str | None:
        """Why `request` (arriving at `local_address`) is refused, or None to let it through."""
        local_ip, port = str(local_address[0]), int(local_address[1])
        names = self.names_for(local_ip)
        extra: tuple[tuple[str, str, int], ...] = self._extra
        hosts = request.headers.get_all("Host")
        if len(hosts) != 1:
            return "no Host header" if not hosts else "several Host headers"
        authority = parse_authority(hosts[0])
        if authority is None:
            return f"malformed Host header {_short(hosts[0])}"
        host, host_port = authority
        host_port = 80 if host_port is None else host_port
        if not ((host in names and host_port == port)
                or any(host == h and host_port == p for _, h, p in extra)):
            return f"Host {_short(hosts[0])} does not name this server"
        origins = request.headers.get_all("Origin")
        if len(origins) > 1:
            return "several Origin headers"
        if origins:
            origin = parse_origin(origins[0])
            if origin is None:
                return f"Origin {_short(origins[0])} is not an origin"
            scheme, o_host, o_port = origin
            if not ((scheme == "http" and o_host in names and o_port == port)
                    or origin in extra):
                return f"Origin {_short(origins[0])} is not this server's"
        if self.token is not None and self.strip_token(request.path) is None:
            return "no valid token (open the URL the server printed)"
        return None

    def strip_token(self, path: str) -> str | None:
        """`path` (with its query) without its leading `/<token>`, as viser serves it; None
        when its first segment is not the token. A path, not a cookie: a browser sends a
        cookie of 127.0.0.1 to every port of 127.0.0.1 (cookies are not scoped by port), so
        any other local server would receive the token; the path goes only where the page
        is. viser's client connects its websocket to the page's address without the query and
        the trailing slash (`ws://host:port/<token>`), so that carries it too."""
        assert self.token is not None
        route, mark, query = path.partition("?")
        if not route.startswith("/"):
            return None
        first, _, rest = route[1:].partition("/")
        given = first.encode("utf-8", "surrogateescape")
        if not hmac.compare_digest(given, self.token.encode()):  # constant time
            return None
        return f"/{rest}{mark}{query}"


def new_token() -> str:
    return secrets.token_urlsafe(18)


def _short(text: object, n: int = 60) -> str:
    s = repr(text)
    return s if len(s) <= n else s[:n - 4] + "...'"


# -- frames -------------------------------------------------------------------------------------


def _finite_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) \
        and abs(x) <= 1e15


def _vector(x: object, n: int) -> bool:
    return isinstance(x, (list, tuple)) and len(x) == n and all(_finite_number(v) for v in x)


_CAMERA_FIELDS: Mapping[str, Callable[[object], bool]] = {
    "wxyz": lambda x: _vector(x, 4),
    "position": lambda x: _vector(x, 3),
    "fov": _finite_number,
    "near": _finite_number,
    "far": _finite_number,
    "image_height": lambda x: _finite_number(x) and 0 <= x <= 100_000,  # type: ignore[operator]
    "image_width": lambda x: _finite_number(x) and 0 <= x <= 100_000,  # type: ignore[operator]
    "look_at": lambda x: _vector(x, 3),
    "up_direction": lambda x: _vector(x, 3),
}
_GUI_UPDATE_FIELDS: Mapping[str, Callable[[object], bool]] = {
    "uuid": lambda x: isinstance(x, str) and 0 < len(x) <= 64,
    "updates": lambda x: isinstance(x, dict) and 0 < len(x) <= 8
    and all(isinstance(k, str) for k in x),
}
_KEY_MODIFIERS = frozenset(("cmd/ctrl", "alt", "shift", "cmd/ctrl+alt", "cmd/ctrl+shift",
                            "alt+shift", "cmd/ctrl+alt+shift"))
_CLICK_FIELDS: Mapping[str, Callable[[object], bool]] = {
    # A click on a clickable node (the scene's robots and subjects): viser looks the name up
    # among the nodes that have click callbacks and ignores any other.
    "name": lambda x: isinstance(x, str) and 0 < len(x) <= 256,
    "instance_index": lambda x: x is None or (isinstance(x, int) and not isinstance(x, bool)
                                              and 0 <= x <= JS_SAFE_INT),
    "ray_origin": lambda x: _vector(x, 3),
    "ray_direction": lambda x: _vector(x, 3),
    "screen_pos": lambda x: _vector(x, 2),
    "modifier": lambda x: x is None or x in _KEY_MODIFIERS,
    "owner": lambda x: isinstance(x, str) and len(x) <= 64,
}
_SCENE_POINTER_FIELDS: Mapping[str, Callable[[object], bool]] = {
    # A click anywhere in the scene (the Edit folder's placing and picking): a ray. The app
    # registers no rectangle selection, so only clicks, with their one screen point.
    "event_type": lambda x: x == "click",
    "ray_origin": lambda x: _vector(x, 3),
    "ray_direction": lambda x: _vector(x, 3),
    "screen_pos": lambda x: isinstance(x, (list, tuple)) and len(x) == 1 and _vector(x[0], 2),
    "modifier": lambda x: x is None or x in _KEY_MODIFIERS,
}
_NODE_NAME = _CLICK_FIELDS["name"]
_OWNER = _CLICK_FIELDS["owner"]
_TRANSFORM_FIELDS: Mapping[str, Callable[[object], bool]] = {
    # A drag of the Edit folder's gizmo: viser looks the name up among its transform controls
    # and ignores any other.
    "name": _NODE_NAME,
    "wxyz": lambda x: _vector(x, 4),
    "position": lambda x: _vector(x, 3),
    "owner": _OWNER,
}
_DRAG_PHASE_FIELDS: Mapping[str, Callable[[object], bool]] = {"name": _NODE_NAME, "owner": _OWNER}


def _id_text(x: object) -> bool:
    return isinstance(x, str) and 0 < len(x) <= 64


def _count(x: object, hi: int) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= hi


_UPLOAD_START_FIELDS: Mapping[str, Callable[[object], bool]] = {
    # `Open scenario`: one small file. Which button, and how many are open, is checked per
    # connection (`UploadGuard`); the bounds here keep viser from buffering anything larger.
    "source_component_uuid": _id_text,
    "transfer_uuid": _id_text,
    "filename": lambda x: isinstance(x, str) and len(x) <= 255,
    "mime_type": lambda x: isinstance(x, str) and len(x) <= 255,
    "part_count": lambda x: _count(x, 1),
    "size_bytes": lambda x: _count(x, MAX_UPLOAD_BYTES),
}
_UPLOAD_PART_FIELDS: Mapping[str, Callable[[object], bool]] = {
    "source_component_uuid": lambda x: x is None or _id_text(x),
    "transfer_uuid": _id_text,
    "part_index": lambda x: _count(x, 0),
    "content": lambda x: isinstance(x, bytes) and len(x) <= MAX_UPLOAD_BYTES,
}
ACCEPTED_MESSAGES: Mapping[str, Mapping[str, Callable[[object], bool]]] = {
    "ViewerCameraMessage": _CAMERA_FIELDS, "GuiUpdateMessage": _GUI_UPDATE_FIELDS,
    "SceneNodeClickMessage": _CLICK_FIELDS, "ScenePointerMessage": _SCENE_POINTER_FIELDS,
    "TransformControlsUpdateMessage": _TRANSFORM_FIELDS,
    "TransformControlsDragStartMessage": _DRAG_PHASE_FIELDS,
    "TransformControlsDragEndMessage": _DRAG_PHASE_FIELDS,
    "FileTransferStartUpload": _UPLOAD_START_FIELDS, "FileTransferPart": _UPLOAD_PART_FIELDS}
"""The client messages that reach viser, with a check of each field. Add a type here when the
app starts using it (`SceneNodeClickMessage`: the scene's clickable robots and subjects;
`ScenePointerMessage`, the transform-control messages and the two upload messages: the Edit
folder)."""
UPLOAD_MESSAGES = frozenset({"FileTransferStartUpload", "FileTransferPart"})


def frame_problem(raw: object) -> str | None:
    """Why a client's frame must not reach viser (None: it may). Checks what viser's decoder
    and handlers assume: a binary msgpack map with a known `type` and exactly its fields."""
    if not isinstance(raw, bytes):
        return "a text frame"
    try:
        mapping = msgspec.msgpack.decode(raw)
    except (msgspec.DecodeError, ValueError, RecursionError):
        return "not msgpack"
    if not isinstance(mapping, dict) or not isinstance(mapping.get("type"), str):
        return "not a message"
    kind = mapping["type"]
    fields = ACCEPTED_MESSAGES.get(kind)
    if fields is None:
        return f"a {_short(kind, 40)} message (not accepted)"
    if set(mapping) - {"type"} != set(fields):
        return f"a {kind} with the wrong fields"
    bad = [name for name, ok in fields.items() if not ok(mapping[name])]
    if bad:
        return f"a {kind} with a malformed {bad[0]}"
    try:
        viser_messages.Message.deserialize(raw)
    except Exception:  # noqa: BLE001 - anything viser's decoder would raise on
        return f"a {kind} viser cannot decode"
    return None


class UploadGuard:
    """One connection's uploads: a start must name an upload button and fit
    `MAX_OPEN_UPLOADS`; a part must belong to a transfer this connection started, in its
    declared size. viser itself buffers parts for any transfer id and lets a start name any
    widget (whose value it then replaces with the file)."""

    def __init__(self, is_upload_button: Callable[[str], bool]) -> None:
        self._is_upload_button = is_upload_button
        self._open: dict[str, int] = {}
        """transfer id -> declared size [bytes]."""

    def problem(self, raw: bytes) -> str | None:
        """Why this (already well-formed) upload frame must not reach viser."""
        message = msgspec.msgpack.decode(raw)
        if message["type"] == "FileTransferStartUpload":
            if not self._is_upload_button(message["source_component_uuid"]):
                return "an upload to a widget that is not an upload button"
            if message["part_count"] != (1 if message["size_bytes"] else 0):
                return "an upload whose part count does not match its size"
            if message["transfer_uuid"] in self._open or len(self._open) >= MAX_OPEN_UPLOADS:
                return "an upload while others are still open"
            if message["part_count"]:
                self._open[message["transfer_uuid"]] = message["size_bytes"]
            return None
        size = self._open.get(message["transfer_uuid"])
        if size is None:
            return "an upload part of no upload this connection started"
        if len(message["content"]) != size:
            return "an upload part of the wrong size"
        del self._open[message["transfer_uuid"]]  # one part is the whole file
        return None


# -- GUI values ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Verdict:
    """What to do with a value a client sent to a widget."""

    accepted: bool
    """False: drop the update (the widget keeps its value)."""
    value: Any = None
    """The value to store when accepted (may differ from the one sent: clamped, typed)."""
    note: str | None = None
    """A short message for the sender (why it was refused or changed); None when silent."""


def _refuse(note: str | None) -> Verdict:
    return Verdict(False, None, note)


def _number(raw: object) -> int | float | None:
    """A JSON/msgpack number (not a bool) or None."""
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        return None
    return raw


def _clamp_number(raw: object, lo: float | None, hi: float | None, integer: bool) -> Verdict:
    v = _number(raw)
    if v is None:
        return _refuse(f"{_short(raw, 30)} is not a number")
    if isinstance(v, float) and not math.isfinite(v):
        return _refuse(f"{v} is not a finite number")
    if integer:
        if isinstance(v, float) and not v.is_integer():
            return _refuse(f"{v:g} is not a whole number")
        lo = -JS_SAFE_INT if lo is None else max(math.ceil(lo), -JS_SAFE_INT)
        hi = JS_SAFE_INT if hi is None else min(math.floor(hi), JS_SAFE_INT)
        value: int | float = int(lo) if v < lo else int(hi) if v > hi else int(v)
    else:
        lo_f = -sys.float_info.max if lo is None else float(lo)
        hi_f = sys.float_info.max if hi is None else float(hi)
        value = lo_f if v < lo_f else hi_f if v > hi_f else float(v)
    if value != v:
        side = "minimum" if v < value else "maximum"
        return Verdict(True, value, f"{v:g} is beyond the {side}; using {value:g}")
    return Verdict(True, value)


def check_gui_value(handle: object, raw: object) -> Verdict:
    """Check a client's `value` for `handle` against the widget's own type and props."""
    if getattr(handle, "disabled", False) or not getattr(handle, "visible", True):
        return _refuse("this control is disabled")
    current: Any = getattr(handle, "value", None)
    if isinstance(handle, viser.GuiButtonHandle):
        return Verdict(True, True) if raw is True else _refuse(None)
    if isinstance(handle, viser.GuiCheckboxHandle):
        if not isinstance(raw, bool):
            return _refuse(f"{_short(raw, 30)} is not true/false")
        return Verdict(True, raw)
    if isinstance(handle, (viser.GuiNumberHandle, viser.GuiSliderHandle)):
        integer = isinstance(current, int) and not isinstance(current, bool)
        return _clamp_number(raw, handle.min, handle.max, integer)
    if isinstance(handle, (viser.GuiDropdownHandle, viser.GuiButtonGroupHandle)):
        options = tuple(handle.options)
        if not isinstance(raw, str) or raw not in options:
            return _refuse(f"{_short(raw, 40)} is not one of the listed options")
        return Verdict(True, raw)
    if isinstance(handle, viser.GuiTextHandle):
        if not isinstance(raw, str):
            return _refuse(f"{_short(raw, 30)} is not text")
        if len(raw) > MAX_TEXT_CHARS:
            return _refuse(f"text longer than {MAX_TEXT_CHARS} characters")
        if not handle.multiline and ("\n" in raw or "\r" in raw):
            return _refuse("a line break in a one-line field")
        return Verdict(True, raw)
    if isinstance(handle, (viser.GuiRgbHandle, viser.GuiRgbaHandle)):
        return _check_tuple(raw, current, [(0, 255)] * len(current), integer=True)
    if isinstance(handle, (viser.GuiVector2Handle, viser.GuiVector3Handle)):
        n = len(current)
        lo = handle.min if handle.min is not None else (None,) * n
        hi = handle.max if handle.max is not None else (None,) * n
        return _check_tuple(raw, current, list(zip(lo, hi, strict=True)), integer=False)
    if isinstance(handle, viser.GuiMultiSliderHandle):
        if not isinstance(raw, (list, tuple)) or not 0 < len(raw) <= 32:
            return _refuse("not a list of slider values")
        verdict = _check_tuple(raw, tuple(raw), [(handle.min, handle.max)] * len(raw),
                               integer=False)
        if verdict.accepted:
            return dataclasses.replace(verdict, value=tuple(sorted(verdict.value)))
        return verdict
    return _refuse("this control does not take input")


def _check_tuple(raw: object, current: Sequence[Any], bounds: list[tuple[Any, Any]], *,
                 integer: bool) -> Verdict:
    if not isinstance(raw, (list, tuple)) or len(raw) != len(current):
        return _refuse(f"expected {len(current)} numbers")
    out, notes = [], []
    for x, (lo, hi) in zip(raw, bounds, strict=True):
        v = _clamp_number(x, lo, hi, integer)
        if not v.accepted:
            return v
        out.append(v.value)
        if v.note:
            notes.append(v.note)
    return Verdict(True, tuple(out), notes[0] if notes else None)


# -- installing the guards into viser ------------------------------------------------------------


_INSTALL_LOCK = threading.Lock()


def _is_upload_frame(raw: bytes) -> bool:
    # A cheap look before decoding twice: msgpack writes the type string verbatim.
    return b"FileTransfer" in raw[:200] and msgspec.msgpack.decode(raw)["type"] in UPLOAD_MESSAGES


class _GuardedConnection:
    """A websocket connection as viser's handler sees it: `recv()` returns only the frames
    `frame_problem` lets through; everything else is delegated."""

    def __init__(self, connection: ws_server.ServerConnection, guard: Guard) -> None:
        self._connection = connection
        self._guard = guard
        self._uploads = UploadGuard(guard.is_upload_button)

    async def recv(self, *args: Any, **kwargs: Any) -> Any:
        while True:
            raw = await self._connection.recv(*args, **kwargs)
            problem = frame_problem(raw)
            if problem is None and _is_upload_frame(raw):
                problem = self._uploads.problem(raw)
            if problem is None:
                return raw
            self._guard.note_dropped(problem)
            if "upload" in problem.lower():
                self._guard.note_upload_refused(problem)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._connection, name)


class Guard:
    """The guards of one server, with counts of what they refused (tests, diagnostics)."""

    def __init__(self, policy: OriginPolicy) -> None:
        self.policy = policy
        self.refused: Counter[str] = Counter()
        """HTTP requests answered 403, by reason."""
        self.dropped: Counter[str] = Counter()
        """Client frames dropped before viser, by reason."""
        self.gui_rejected: Counter[str] = Counter()
        """GUI values refused or changed, by widget label."""
        self.serve_wrapped = False
        self.gui_wrapped = False
        self._lock = threading.Lock()
        self._printed: set[str] = set()
        self._last_notified: dict[int, float] = {}
        self._corrected: dict[tuple[Any, str], float] = {}
        """(client, widget uuid) -> when a correction was last sent."""
        self.server: viser.ViserServer | None = None
        self.on_upload_refused: Callable[[str], None] | None = None
        """Called (on viser's event loop) with the reason when an upload is refused, e.g. a
        file over `MAX_UPLOAD_BYTES` (the app tells the browsers; the guard cannot tell which
        client sent it)."""

    def is_upload_button(self, uuid: str) -> bool:
        handle = self.server.gui._gui_input_handle_from_uuid.get(uuid) if self.server else None
        return isinstance(handle, viser.GuiUploadButtonHandle) and not handle._impl.removed

    def note_upload_refused(self, problem: str) -> None:
        if self.on_upload_refused is not None:
            try:
                self.on_upload_refused(problem)
            except Exception as exc:  # noqa: BLE001 - a listener must not end the connection
                print(f"sar_viz: upload listener failed: {exc}", file=sys.stderr, flush=True)

    # -- one line on stderr per kind of refusal (a flood must not flood the console) ----------

    def _say_once(self, key: str, line: str) -> None:
        with self._lock:
            if key in self._printed or len(self._printed) > 100:
                return
            self._printed.add(key)
        print(f"sar_viz: {line}", file=sys.stderr, flush=True)

    def note_dropped(self, problem: str) -> None:
        self.dropped[problem] += 1
        self._say_once(f"drop:{problem}", f"ignored a client message: {problem} (further "
                                          "ones like it are ignored silently)")

    # -- HTTP ---------------------------------------------------------------------------------

    def wrap_process_request(self, inner: Callable[..., Any] | None) -> Callable[..., Any]:
        policy = self.policy

        async def process_request(connection: ws_server.ServerConnection,
                                  request: Request) -> Response | None:
            reason = policy.refusal(request, connection.local_address)
            if reason is not None:
                self.refused[reason] += 1
                self._say_once(f"refuse:{reason}",
                               f"refused a request from {connection.remote_address[0]}: "
                               f"{reason} (see --allow-origin in docs/network.md)")
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"Forbidden: {reason}\n")
            if policy.token is not None:
                path = policy.strip_token(request.path)
                assert path is not None  # refused above otherwise
                request = dataclasses.replace(request, path=path)
            response = inner(connection, request) if inner is not None else None
            if isinstance(response, Awaitable):
                response = await response
            if policy.token is not None and response is not None:
                # The page's address holds the token: a link or request from it to another
                # site must not name it in a Referer header.
                response.headers["Referrer-Policy"] = "no-referrer"
            return response

        return process_request

    def wrap_handler(self, handler: Callable[[Any], Awaitable[None]]
                     ) -> Callable[[ws_server.ServerConnection], Awaitable[None]]:
        async def guarded(connection: ws_server.ServerConnection) -> None:
            await handler(_GuardedConnection(connection, self))

        return guarded

    # -- GUI ----------------------------------------------------------------------------------

    def install_gui_guard(self, server: viser.ViserServer) -> None:
        """Put `_gui_update` in place of viser's own GUI update handler (which it then calls
        with the checked value)."""
        self.server = server
        websock = server._websock_server
        handlers = websock._incoming_handlers.get(viser_messages.GuiUpdateMessage, [])
        original = server.gui._handle_gui_updates
        for i, h in enumerate(handlers):
            if h == original:
                self._viser_gui_update = original
                handlers[i] = self._gui_update
                self.gui_wrapped = True
                return

    async def _gui_update(self, client_id: Any, message: Any) -> None:
        assert self.server is not None
        handle = self.server.gui._gui_input_handle_from_uuid.get(message.uuid)
        if handle is None or handle._impl.removed:
            return
        label = str(getattr(handle, "label", "?"))
        updates = message.updates
        if "value" not in updates or len(updates) != 1:
            # The browser only ever sends {"value": ...}; other keys would set viser's
            # internal handle state (labels, options, callbacks...) for everyone.
            self.gui_rejected[label] += 1
            return
        raw = updates["value"]
        verdict = check_gui_value(handle, raw)
        if verdict.accepted:
            done = self._viser_gui_update(client_id, viser_messages.GuiUpdateMessage(
                message.uuid, {"value": verdict.value}))
            if isinstance(done, Awaitable):
                await done
        if verdict.note is not None or not verdict.accepted:
            self.gui_rejected[label] += 1
        is_button = isinstance(handle, viser.GuiButtonHandle)
        key = (client_id, message.uuid)
        now = time.monotonic()
        corrected = not verdict.accepted or not _same(verdict.value, raw)
        if not is_button and (corrected or now - self._corrected.get(key, -1e9) < ECHO_WINDOW_S):
            # The sender shows what it sent: show it the value in effect. Broadcast, so this
            # correction is ordered with every other update of the widget.
            self.server._websock_server.queue_message(
                viser_messages.GuiUpdateMessage(message.uuid, {"value": handle.value}))
            if corrected:
                self._corrected[key] = now
                if len(self._corrected) > 10_000:  # clients come and go: forget old ones
                    self._corrected = {k: t for k, t in self._corrected.items()
                                       if now - t < ECHO_WINDOW_S}
        if verdict.note is not None:
            self._notify(client_id, label, verdict.note, adjusted=verdict.accepted)

    def _notify(self, client_id: Any, label: str, note: str, *, adjusted: bool) -> None:
        """Tell the sender (only) why its input was refused or changed."""
        assert self.server is not None
        now = time.monotonic()
        if now - self._last_notified.get(client_id, -1e9) < NOTIFY_INTERVAL_S:
            return
        self._last_notified[client_id] = now
        client = self.server.get_clients().get(client_id)
        if client is not None:
            title = f"{label}: adjusted" if adjusted else f"{label}: input not accepted"
            client.add_notification(title, note, auto_close_seconds=4.0,
                                    color="yellow" if adjusted else "red")


def _same(a: object, b: object) -> bool:
    return type(a) is type(b) and a == b or (
        isinstance(a, tuple) and isinstance(b, list) and list(a) == b)


class _OneLineLogs(logging.Filter):
    """websockets logs client-caused failures with tracebacks: a connection that closes before
    sending a request (a browser's speculative pre-connect, a port scan) is dropped silently,
    as viser itself does; anything else becomes one line."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.getMessage() in ("opening handshake failed",):
            return False
        if record.exc_info and record.exc_info[1] is not None:
            exc = record.exc_info[1]
            record.msg = f"sar_viz: websocket: {record.getMessage()} ({type(exc).__name__}: " \
                         f"{str(exc)[:200]})"
            record.args = None
            record.exc_info = None
            record.exc_text = None
        return True


_LOG_FILTER = _OneLineLogs()


def _quiet_event_loop_errors(loop: asyncio.AbstractEventLoop) -> None:
    """Errors in viser's event loop tasks become one line each, never a traceback."""
    def handler(_: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        exc = context.get("exception")
        detail = f"{type(exc).__name__}: {str(exc)[:200]}" if exc is not None else ""
        print(f"sar_viz: ignored an error in the server's event loop: "
              f"{context.get('message', '')} {detail}".rstrip(), file=sys.stderr, flush=True)

    loop.call_soon_threadsafe(loop.set_exception_handler, handler)


def start_guarded_server(host: str, port: int, policy: OriginPolicy, *,
                         label: str) -> tuple[viser.ViserServer, Guard]:
    """A started `ViserServer` on (host, port) with every guard of this module in place."""
    guard = Guard(policy)
    for name in ("websockets.server", "websockets"):
        logger = logging.getLogger(name)
        if _LOG_FILTER not in logger.filters:
            logger.addFilter(_LOG_FILTER)
    original_serve = ws_server.serve

    def serve(handler: Any, *args: Any, **kwargs: Any) -> Any:
        guard.serve_wrapped = True
        kwargs["process_request"] = guard.wrap_process_request(kwargs.get("process_request"))
        kwargs["max_size"] = MAX_FRAME_BYTES
        return original_serve(guard.wrap_handler(handler), *args, **kwargs)

    with _INSTALL_LOCK:
        ws_server.serve = serve  # type: ignore[misc,assignment]
        try:
            # viser prints its own banner whatever `verbose` says, with the URL as bound
            # (http://0:PORT for --host 0, no token): the app prints the URL to open instead.
            with contextlib.redirect_stdout(io.StringIO()):
                server = viser.ViserServer(host=host, port=port, verbose=False, label=label)
        finally:
            ws_server.serve = original_serve  # type: ignore[misc]
    guard.install_gui_guard(server)
    if not (guard.serve_wrapped and guard.gui_wrapped):
        server.stop()
        raise RuntimeError(
            f"viser {viser.__version__}: could not install the connection guards "
            f"(websocket hook {'ok' if guard.serve_wrapped else 'missing'}, GUI hook "
            f"{'ok' if guard.gui_wrapped else 'missing'}); refusing to serve unguarded")
    _quiet_event_loop_errors(server._event_loop)
    return server, guard
