"""An OpenAI-compatible chat-completions endpoint on 127.0.0.1 for tests: a few lines of http.server.

By default it answers every request with ``content``; with ``answer`` set it answers each request with
``answer(prompt)`` instead, so a test can stand in a rule-following "model" behind the real client.
The ``chat`` fixture of conftest.py serves one per test.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class ChatServer(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self):
        super().__init__(("127.0.0.1", 0), _ChatHandler)
        self.requests: list[dict] = []
        self.status, self.content, self.delay_s, self.raw_body = 200, str([0.0] * 7), 0.0, None
        self.answer: Callable[[str], str] | None = None  # prompt -> content, when set
        self._lock = threading.Lock()

    @property
    def base_url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/v1"

    def handle_error(self, request, client_address):
        pass  # the slow test's client hangs up before the answer; that is the point


class _ChatHandler(BaseHTTPRequestHandler):
    def do_POST(self):
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        server: ChatServer = self.server
        with server._lock:
            server.requests.append({"path": self.path, "headers": dict(self.headers), "body": body})
        time.sleep(server.delay_s)
        content = server.content if server.answer is None else server.answer(body["messages"][-1]["content"])
        answer = {"choices": [{"index": 0, "message": {"role": "assistant", "content": content}}]}
        payload = (server.raw_body or json.dumps(answer)).encode()
        self.send_response(server.status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(payload)))
        self.end_headers()
        self.wfile.write(payload)

    def log_message(self, *args):
        pass
