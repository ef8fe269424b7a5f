"""A small client of the Foxglove WebSocket protocol for the tests (``websockets``' sync client).

It speaks the protocol as the Foxglove app does: the handshake offers the subprotocols
``foxglove.sdk.v1`` (what foxglove-sdk serves) and ``foxglove.websocket.v1``; JSON control
messages (``serverInfo``, ``advertise``, ``advertiseServices``, ``subscribe``, ``unsubscribe``,
``serviceCallFailure``), binary messages (opcode 1 message data: subscription id u32, log time
u64, payload; 2 time; 3 service call response) and the binary service call request (opcode 2:
service id, call id, encoding length + encoding, payload). Payloads are decoded with the schema
the server advertised: protobuf through ``google.protobuf`` from the advertised
FileDescriptorSet, JSON by ``json``.
"""
from __future__ import annotations

import base64
import json
import re
import struct
import time
from dataclasses import dataclass

from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
LIVE_LINE = re.compile(r"live view on (ws://\S+)")


def protobuf_class(schema_name: str, schema_b64: str):
    """The message class of ``schema_name`` from an advertised base64 FileDescriptorSet."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


@dataclass
class Message:
    topic: str
    log_time: int
    data: object  # decoded: a protobuf message or a dict


class FoxgloveClient:
    def __init__(self, url: str, timeout: float = 30.0):
        self._conn = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout, max_size=None)
        self.ws = self._conn.__enter__()
        self.timeout = timeout
        self.server_info = None
        self.channels: dict[int, dict] = {}
        self.services: dict[str, dict] = {}
        self.subs: dict[int, dict] = {}
        self.responses: dict[int, tuple[str, bytes]] = {}
        self.failures: dict[int, str] = {}
        self.times: list[int] = []
        self.messages: list[Message] = []
        self._decoders: dict[int, object] = {}
        self._next_sub = 1
        self._next_call = 1

    # ------------------------------------------------------------ receiving
    def _handle(self, m) -> Message | None:
        if isinstance(m, str):
            d = json.loads(m)
            op = d.get("op")
            if op == "serverInfo":
                self.server_info = d
            elif op == "advertise":
                for c in d["channels"]:
                    self.channels[c["id"]] = c
            elif op == "advertiseServices":
                for s in d["services"]:
                    self.services[s["name"]] = s
            elif op == "serviceCallFailure":
                self.failures[d["callId"]] = d.get("message", "")
            return None
        op = m[0]
        if op == 1:
            sub_id, log_time = struct.unpack_from("<IQ", m, 1)
            ch = self.subs[sub_id]
            msg = Message(ch["topic"], log_time, self.decode(ch, m[13:]))
            self.messages.append(msg)
            return msg
        if op == 2:
            self.times.append(struct.unpack_from("<Q", m, 1)[0])
        elif op == 3:
            _sid, call_id, n = struct.unpack_from("<III", m, 1)
            enc = m[13:13 + n].decode()
            self.responses[call_id] = (enc, bytes(m[13 + n:]))
        return None

    def decode(self, ch: dict, payload: bytes):
        if ch["encoding"] == "json":
            return json.loads(payload)
        if ch["encoding"] == "protobuf":
            cls = self._decoders.get(ch["id"])
            if cls is None:
                cls = self._decoders[ch["id"]] = protobuf_class(ch["schemaName"], ch["schema"])
            return cls.FromString(payload)
        raise AssertionError(f"no decoder for encoding {ch['encoding']!r}")

    def pump(self, until, timeout: float | None = None):
        """Receive until ``until()`` is true; AssertionError after ``timeout`` s."""
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not until():
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError("timed out waiting for the server")
            try:
                self._handle(self.ws.recv(timeout=left))
            except TimeoutError:
                continue

    def drain(self, max_seconds: float = 120.0) -> None:
        """Receive until the server closes the connection (the run ended)."""
        from websockets.exceptions import ConnectionClosed

        end = time.monotonic() + max_seconds
        try:
            while time.monotonic() < end:
                try:
                    self._handle(self.ws.recv(timeout=1.0))
                except TimeoutError:
                    continue
        except ConnectionClosed:
            return
        raise AssertionError("the server did not close the connection")

    def wait_advertised(self, topics, services=()) -> None:
        self.pump(lambda: self.server_info is not None
                  and set(topics) <= {c["topic"] for c in self.channels.values()}
                  and set(services) <= set(self.services))

    # ------------------------------------------------------------ sending
    def subscribe(self, topics) -> None:
        subs = []
        by_topic = {c["topic"]: c for c in self.channels.values()}
        for t in topics:
            sid = self._next_sub
            self._next_sub += 1
            self.subs[sid] = by_topic[t]
            subs.append({"id": sid, "channelId": by_topic[t]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def call(self, service: str, request: dict | None = None, timeout: float | None = None) -> dict:
        """Call a service with a JSON request; the decoded JSON response."""
        s = self.services[service]
        cid = self._next_call
        self._next_call += 1
        enc = b"json"
        payload = json.dumps(request or {}).encode()
        self.ws.send(struct.pack("<BIII", 2, s["id"], cid, len(enc)) + enc + payload)
        self.pump(lambda: cid in self.responses or cid in self.failures, timeout)
        if cid in self.failures:
            raise AssertionError(f"service {service} failed: {self.failures[cid]}")
        enc_r, data = self.responses[cid]
        assert enc_r == "json", enc_r
        return json.loads(data)

    def close(self) -> None:
        self._conn.__exit__(None, None, None)


def live_url(proc, timeout: float = 120.0, lines: list | None = None) -> str:
    """Read ``proc``'s stderr until its ``live view on ws://...`` line; the URL."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line:
            if proc.poll() is not None:
                raise AssertionError(f"the run ended (exit {proc.returncode}) before serving: "
                                     + "".join(lines or []))
            continue
        if lines is not None:
            lines.append(line)
        m = LIVE_LINE.search(line)
        if m:
            return m.group(1)
    raise AssertionError("no 'live view on' line")
