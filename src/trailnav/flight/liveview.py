"""A flight, live in Foxglove: the flight log's channels served over the Foxglove WebSocket protocol.

``LiveView`` is a second sink of ``McapLog``: every message the log writes (same topic, same JSON schema, same
payload) is also published on a ``foxglove-sdk`` WebSocket server, so one Foxglove layout
(``docs/foxglove-layout.json``, built by ``flight.foxglove_layout``) shows a live flight and a recorded one.
Connect Foxglove (desktop or https://app.foxglove.dev) to ``ws://HOST:PORT`` ("Open connection", Foxglove
WebSocket).

It must never slow the flight: publishing hands the bytes to the SDK's server, which queues them per viewer
(a bounded backlog; a slow viewer loses its oldest messages, not the flight its time) and sends them from its
own threads; with no viewer subscribed to a channel nothing is sent at all. Viewers connect and leave at will.
A message a viewer needs even when it joins late (the trail's centre line, logged once at the start) is kept
and published again with the next message after a viewer subscribes.
"""

from __future__ import annotations

import json
import threading

from ..errors import BadInputError

DEFAULT_PORT = 8765  # Foxglove's default WebSocket port
LATCHED = ("/trail/centreline",)  # published once per flight: each new subscriber gets the last one


class LiveView:
    """``publish(topic, schema_name, schema, log_time_ns, data)`` for every logged message; ``close()`` stops the
    server. ``port`` 0 picks a free one (``self.port`` says which)."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, name: str = "trailnav",
                 backlog: int = 256):
        import foxglove
        from foxglove.websocket import ServerListener

        if not 0 <= int(port) <= 65535:
            raise BadInputError(f"--live-port must be 0-65535, got {port}")
        self._foxglove = foxglove
        self._context = foxglove.Context()  # its own: nothing else logged in the process reaches the viewers
        self._channels: dict[str, object] = {}
        self._latched: dict[str, tuple[int, bytes]] = {}
        self._resend = False
        self._lock = threading.Lock()
        self.published = 0
        self.subscriptions = 0
        self.viewers_seen: set[int] = set()
        view = self

        class _Listener(ServerListener):
            def on_subscribe(self, client, channel) -> None:
                view._on_subscribe(client.id, channel.topic)

        try:
            self._server = foxglove.start_server(name=name, host=host, port=int(port), context=self._context,
                                                 server_listener=_Listener(), message_backlog_size=backlog)
        except Exception as e:  # noqa: BLE001 - the SDK raises its own error types for a taken port
            raise BadInputError(f"live view: cannot serve on {host}:{port} ({e})") from None
        self.host, self.port = host, int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _channel(self, topic: str, schema_name: str, schema: dict):
        ch = self._channels.get(topic)
        if ch is None:
            fg = self._foxglove
            ch = fg.Channel(topic, message_encoding="json", context=self._context,
                            schema=fg.Schema(name=schema_name, encoding="jsonschema",
                                             data=json.dumps(schema).encode()))
            self._channels[topic] = ch
        return ch

    def publish(self, topic: str, schema_name: str, schema: dict, log_time_ns: int, data: bytes) -> None:
        with self._lock:
            ch = self._channel(topic, schema_name, schema)
            if topic in LATCHED:
                self._latched[topic] = (log_time_ns, data)
            resend, self._resend = self._resend, False
        ch.log(data, log_time=log_time_ns)
        self.published += 1
        if resend:  # a viewer subscribed since the last message: what it missed of the latched topics
            for t, (ns, kept) in list(self._latched.items()):
                self._channels[t].log(kept, log_time=ns)

    def _on_subscribe(self, client_id: int, topic: str) -> None:
        # on the SDK's thread; the flight's next publish sends the latched messages (the subscription is in place
        # by then)
        with self._lock:
            self.subscriptions += 1
            self.viewers_seen.add(client_id)
            if topic in self._latched:
                self._resend = True

    def summary(self) -> dict:
        return {"url": self.url, "channels": len(self._channels), "published": self.published,
                "subscriptions": self.subscriptions, "viewers": len(self.viewers_seen)}

    def close(self) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None


SUBPROTOCOL = "foxglove.sdk.v1"  # what the SDK's server speaks (Foxglove's app and the protocol's v1 clients)


class Viewer:
    """A live-view client, as Foxglove is one: it subscribes to every channel the server advertises (or those in
    ``topics``) and keeps, per topic, the messages received, their bytes and the last payload (JSON). It runs on
    a thread of its own; ``close()`` disconnects (``abrupt``: drops the TCP connection without a closing
    handshake, as a viewer whose network fails). For ``bench pilot --live`` and the tests."""

    def __init__(self, url: str, topics: tuple[str, ...] | None = None, connect_timeout_s: float = 10.0):
        self.url, self.topics = url, topics
        self.counts: dict[str, int] = {}
        self.bytes = 0
        self.last: dict[str, dict] = {}
        self.schemas: dict[str, str] = {}
        self.error: str | None = None
        self._connected = threading.Event()
        self._stop = threading.Event()
        self._abrupt = False
        self._thread = threading.Thread(target=self._run, name="live-viewer", daemon=True)
        self._thread.start()
        if not self._connected.wait(connect_timeout_s):
            self.close()
            raise BadInputError(f"live view: no server at {url} ({self.error or 'no answer'})")

    def _run(self) -> None:
        import asyncio

        try:
            asyncio.run(self._session())
        except Exception as e:  # noqa: BLE001 - reported on the object, a viewer's failure is not the flight's
            if not self._abrupt:
                self.error = str(e) or type(e).__name__

    async def _session(self) -> None:
        import asyncio
        import struct

        import websockets

        async with websockets.connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
            self._connected.set()
            by_sub: dict[int, str] = {}
            sub_of: dict[int, int] = {}  # channel id -> our subscription id
            while not self._stop.is_set():
                try:
                    m = await asyncio.wait_for(ws.recv(), timeout=0.1)
                except asyncio.TimeoutError:
                    continue
                if isinstance(m, str):
                    msg = json.loads(m)
                    if msg.get("op") == "advertise":
                        subs = []
                        for ch in msg["channels"]:
                            if self.topics is None or ch["topic"] in self.topics:
                                sid = len(by_sub) + 1
                                by_sub[sid], sub_of[ch["id"]] = ch["topic"], sid
                                self.schemas[ch["topic"]] = ch.get("schemaName", "")
                                subs.append({"id": sid, "channelId": ch["id"]})
                        if subs:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    elif msg.get("op") == "status" and str(msg.get("message", "")).startswith("Unknown channel ID"):
                        # the SDK's server can refuse a subscription sent the moment a channel is advertised
                        # (it has not finished adding it): ask again shortly, as Foxglove's app, which waits
                        cid = int(str(msg["message"]).rsplit(":", 1)[-1])
                        if cid in sub_of:
                            await asyncio.sleep(0.05)
                            await ws.send(json.dumps({"op": "subscribe",
                                                      "subscriptions": [{"id": sub_of[cid], "channelId": cid}]}))
                elif len(m) >= 13 and m[0] == 1:  # message data: op, subscription id, log time, payload
                    topic = by_sub.get(struct.unpack_from("<I", m, 1)[0])
                    if topic is not None:
                        self.counts[topic] = self.counts.get(topic, 0) + 1
                        self.bytes += len(m)
                        self.last[topic] = json.loads(m[13:])
            if self._abrupt:
                ws.transport.abort()

    def close(self, abrupt: bool = False) -> None:
        self._abrupt = abrupt
        self._stop.set()
        self._thread.join(timeout=5.0)
