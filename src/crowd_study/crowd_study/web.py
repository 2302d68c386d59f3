"""The game's web server: loopback only, standard library, JSON polled by the pages.

    GET  /                    the player's page (the start form while no session runs)
    GET  /experimenter        the experimenter's page (the estimator's belief about the player)
    GET  /state               what the player's screen shows (JSON)
    GET  /experimenter/state  the same plus the belief (JSON)
    POST /start               the start form (participant_id, group, p, e, n)
    POST /keys                the held direction keys ({"up": true, ...})

A malformed request is answered 400 with one line (``{"error": "..."}``).
"""

from __future__ import annotations

import json
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, Protocol

from .keys import KeyMessageError, KeyState, parse_keys
from .session import SessionError

HOST = "127.0.0.1"
WEB_DIR = Path(__file__).resolve().parent / "web"
PAGES = {"/": "index.html", "/experimenter": "experimenter.html"}
MAX_BODY_BYTES = 4096


class Backend(Protocol):
    """What the server serves: the lobby before a session, the game node during one."""

    def state(self, experimenter: bool) -> dict[str, Any]: ...

    def start(self, form: Any) -> dict[str, Any]: ...   # raises SessionError

    def keys(self, keys: KeyState) -> None: ...


class _Handler(BaseHTTPRequestHandler):
    backend: Backend

    def log_message(self, format: str, *args: Any) -> None:   # polling would flood the log
        return

    def _send(self, status: int, body: bytes, content_type: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: int, data: Any) -> None:
        self._send(status, json.dumps(data).encode(), "application/json")

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        if path in PAGES:
            self._send(HTTPStatus.OK, (WEB_DIR / PAGES[path]).read_bytes(), "text/html; charset=utf-8")
        elif path in ("/state", "/experimenter/state"):
            self._json(HTTPStatus.OK, self.backend.state(experimenter=path != "/state"))
        else:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no page {path}"})

    def do_POST(self) -> None:
        length = int(self.headers.get("Content-Length") or 0)
        if length > MAX_BODY_BYTES:
            self._json(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, {"error": f"request body over {MAX_BODY_BYTES} bytes"})
            return
        try:
            message = json.loads(self.rfile.read(length) or b"null")
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            self._json(HTTPStatus.BAD_REQUEST, {"error": f"{self.path}: not JSON: {err}"})
            return
        try:
            if self.path == "/keys":
                self.backend.keys(parse_keys(message))
                self._json(HTTPStatus.OK, {"ok": True})
            elif self.path == "/start":
                self._json(HTTPStatus.OK, self.backend.start(message))
            else:
                self._json(HTTPStatus.NOT_FOUND, {"error": f"no action {self.path}"})
        except (KeyMessageError, SessionError) as err:
            self._json(HTTPStatus.BAD_REQUEST, {"error": str(err)})


class WebServer:
    """The server on 127.0.0.1:`port` (0: any free port) in a thread of its own."""

    def __init__(self, backend: Backend, port: int) -> None:
        handler = type("Handler", (_Handler,), {"backend": backend})
        try:
            self.httpd = ThreadingHTTPServer((HOST, port), handler)
        except OSError as err:
            raise OSError(f"cannot serve on {HOST}:{port}: {err.strerror or err}") from None
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="game-web", daemon=True)
        self.thread.start()

    @property
    def port(self) -> int:
        return int(self.httpd.server_address[1])

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join()
