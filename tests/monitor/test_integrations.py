"""Alerts to MQTT (Home Assistant discovery) and a webhook, fed from the outbox.

The broker is a real mosquitto started by the test on a free loopback port;
the webhook receiver is a real HTTP server on loopback.
"""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest

from interfaces.keys import Keys
from interfaces.messages import Alert, AlertAck, EmergencyClass, decode
from interfaces.session import payload_bytes
from robot_app.integrations import (
    AlertForwarder,
    MqttSettings,
    MqttSink,
    WebhookSettings,
    WebhookSink,
)
from skills.alert import Outbox
from tests.conftest import free_port

JPEG = base64.b64encode(b"\xff\xd8\xff\xe0 a tiny stand-in JPEG \xff\xd9").decode()


def _alert(alert_id: str = "a1", cls: str = "fall") -> Alert:
    return Alert(
        alert_id=alert_id,
        robot_id="robot",
        emergency_class=EmergencyClass(cls),
        room="office",
        position=(7.4, 2.6),
        confidence=0.9,
        reasoning="Yes. A person is lying on the floor.",
        t=time.time(),
        image_jpeg_b64=JPEG,
        trigger_label="Thump, thud",
    )


def _until(what: str, check: Any, timeout: float = 15.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = check()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


class Broker:
    """mosquitto on 127.0.0.1:port, started and stopped by the test."""

    def __init__(self, port: int, workdir: Path) -> None:
        exe = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
        if not Path(exe).exists():
            pytest.skip("mosquitto is not installed (make test installs it)")
        self.exe = exe
        self.port = port
        self.conf = workdir / "mosquitto.conf"
        self.conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\n")
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [self.exe, "-c", str(self.conf)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.terminate()
            self.proc.wait(timeout=10)
            self.proc = None


class Listener:
    """A plain MQTT subscriber, as Home Assistant is one."""

    def __init__(self, port: int) -> None:
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion

        self.messages: dict[str, bytes] = {}
        self.history: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self.client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="test-listener")
        self.client.on_connect = lambda c, *_: c.subscribe(
            [("homeassistant/#", 1), ("homeemergency/#", 1)]
        )
        self.client.on_message = self._on_message
        self.client.connect_async("127.0.0.1", port)
        self.client.loop_start()

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        with self._lock:
            self.messages[msg.topic] = msg.payload
            self.history.append((msg.topic, msg.payload))

    def get(self, topic: str) -> bytes | None:
        with self._lock:
            return self.messages.get(topic)

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    b = Broker(free_port(), tmp_path)
    try:
        yield b
    finally:
        b.stop()


def test_mqtt_gets_alerts_made_while_the_broker_was_down_and_acks_flow_back(
    broker: Broker, tmp_path: Path
) -> None:
    outbox = Outbox(tmp_path / "alerts.sqlite")
    acks: list[tuple[str, str]] = []
    holder: list[AlertForwarder] = []
    sink = MqttSink(
        MqttSettings(port=broker.port), "robot", lambda i, by: holder[0].acknowledge(i, by)
    )
    forwarder = AlertForwarder(outbox, [sink], on_ack=lambda i, by: acks.append((i, by)))
    holder.append(forwarder)
    listener = None
    try:
        # The alert is raised while nothing listens on the broker's port.
        outbox.add(_alert())
        _until("a failed attempt", lambda: outbox.deliveries("a1"))
        assert outbox.deliveries("a1")[0]["delivered_at"] is None
        assert "not connected" in outbox.deliveries("a1")[0]["last_error"]

        broker.start()
        listener = Listener(broker.port)
        base = "homeemergency/robot"
        state = f"{base}/fall/state"
        _until("the alert on the broker", lambda: listener.get(state) == b"ON", timeout=30)

        # Home Assistant discovery: a binary sensor per class, a camera, a button.
        node = "home_emergency_robot"
        fall = json.loads(listener.get(f"homeassistant/binary_sensor/{node}/fall/config") or b"")
        assert fall["state_topic"] == state and fall["device_class"] == "safety"
        assert json.loads(listener.get(f"homeassistant/binary_sensor/{node}/fire/config") or b"")
        camera = json.loads(listener.get(f"homeassistant/camera/{node}/alert_image/config") or b"")
        assert listener.get(camera["topic"]) == base64.b64decode(JPEG)
        button = json.loads(listener.get(f"homeassistant/button/{node}/acknowledge/config") or b"")
        attrs = json.loads(listener.get(f"{base}/fall/attributes") or b"")
        assert attrs["room"] == "office" and attrs["alert_id"] == "a1"
        assert listener.get(f"{base}/status") == b"online"

        # Pressing "Acknowledge" in Home Assistant publishes on the button's topic.
        listener.client.publish(button["command_topic"], button["payload_press"], qos=1)
        _until("the acknowledgement in the outbox", lambda: not outbox.pending())
        assert outbox.all()[0]["acked_by"] == "mqtt"
        assert acks == [("a1", "mqtt")]  # told to the robot (published on Zenoh)
        _until("the sensor to turn off", lambda: listener.get(state) == b"OFF")
        delivered = {(d["event"], d["delivered_at"] is not None) for d in outbox.deliveries("a1")}
        assert delivered == {("raised", True), ("acked", True)}
    finally:
        forwarder.close()
        if listener is not None:
            listener.close()
        outbox.close()


class Hook(BaseHTTPRequestHandler):
    """Fails the first two requests (503), then accepts and acknowledges."""

    received: list[tuple[dict[str, Any], dict[str, str]]] = []
    fail_first = 2

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        pass

    def do_POST(self) -> None:  # noqa: N802
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        type(self).received.append((body, dict(self.headers)))
        if len(type(self).received) <= type(self).fail_first:
            self.send_response(503)
            self.send_header("Content-Length", "0")
            self.end_headers()
            return
        answer = json.dumps({"acknowledged": body["event"] == "alert"}).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(answer)))
        self.end_headers()
        self.wfile.write(answer)


def test_webhook_is_retried_until_accepted_and_its_ack_flows_back(
    tmp_path: Path, session: Any
) -> None:
    Hook.received = []
    server = ThreadingHTTPServer(("127.0.0.1", 0), Hook)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    keys = Keys()
    seen: list[AlertAck] = []
    sub = session.declare_subscriber(
        keys.alert_ack, lambda s: seen.append(decode(AlertAck, payload_bytes(s)))
    )
    outbox = Outbox(tmp_path / "alerts.sqlite")
    url = f"http://127.0.0.1:{server.server_address[1]}/hook"

    def publish_ack(alert_id: str, by: str) -> None:
        session.put(keys.alert_ack, AlertAck(alert_id=alert_id, by=by).encode())

    forwarder = AlertForwarder(
        outbox, [WebhookSink(WebhookSettings(url=url, token="s3cret"))], publish_ack, poll_s=0.05
    )
    # Short retry delays for the test: 1 s, 2 s would double its time for nothing.
    forwarder.max_retry_s = 0.2
    try:
        outbox.add(_alert("w1"))
        _until("the webhook to accept", lambda: outbox.all()[0]["acked_at"] is not None)
        bodies = [b for b, _ in Hook.received]
        assert [b["event"] for b in bodies[:3]] == ["alert"] * 3  # two 503s, then accepted
        keys_sent = {h["Idempotency-Key"] for _, h in Hook.received[:3]}
        assert keys_sent == {"w1:raised"}
        assert Hook.received[0][1]["Authorization"] == "Bearer s3cret"
        assert bodies[0]["alert"]["image_jpeg_b64"] == JPEG
        assert outbox.all()[0]["acked_by"] == "webhook"
        _until("the ack on Zenoh", lambda: seen)
        assert seen[0].alert_id == "w1" and seen[0].by == "webhook"
        # The acknowledgement is itself delivered, once.
        _until("the acknowledged event", lambda: len(Hook.received) >= 4)
        assert Hook.received[3][0]["event"] == "acknowledged"
        assert forwarder.run_once() == 0  # nothing else is due
        assert len(Hook.received) == 4
    finally:
        forwarder.close()
        sub.undeclare()
        outbox.close()
        server.shutdown()
        server.server_close()


def test_an_outbox_reopened_after_a_restart_does_not_deliver_twice(tmp_path: Path) -> None:
    Hook.received = []
    Hook.fail_first = 0
    server = ThreadingHTTPServer(("127.0.0.1", 0), Hook)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}/hook"
    path = tmp_path / "alerts.sqlite"
    try:
        outbox = Outbox(path)
        outbox.add(_alert("r1"))
        fwd = AlertForwarder(outbox, [WebhookSink(WebhookSettings(url=url))])
        _until("the alert and its acknowledgement", lambda: len(Hook.received) >= 2)
        fwd.close()
        outbox.close()
        again = Outbox(path)  # the robot restarted
        fwd2 = AlertForwarder(again, [WebhookSink(WebhookSettings(url=url))], start=False)
        assert fwd2.run_once() == 0
        assert [b["event"] for b, _ in Hook.received] == ["alert", "acknowledged"]
        fwd2.close()
        again.close()
    finally:
        Hook.fail_first = 2
        server.shutdown()
        server.server_close()


def test_a_demo_alert_reaches_the_webhook_named_in_the_config(tmp_path: Path) -> None:
    from robot_app.config import load_config
    from robot_app.demo import demo_episode, example_scene_path
    from robot_app.launch import run_episode
    from sim_backend.scene import load_scene

    Hook.received = []
    Hook.fail_first = 0
    server = ThreadingHTTPServer(("127.0.0.1", 0), Hook)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/hook"
        cfg = load_config(overrides={"integrations.webhook.url": url})
        run = run_episode(load_scene(example_scene_path()), demo_episode(), cfg)
        assert run.outcome is not None and run.outcome.outcome == "alert"
        # Delivered by the time the robot has shut down (its last forwarding pass).
        alert = Hook.received[0][0]
        assert alert["event"] == "alert" and alert["alert"]["room"] == "office"
        assert alert["alert"]["image_jpeg_b64"]
    finally:
        Hook.fail_first = 2
        server.shutdown()
        server.server_close()


def test_a_bad_integrations_section_is_one_config_error() -> None:
    from robot_app.config import ConfigError, load_config

    with pytest.raises(ConfigError, match=r"integrations\.webhook\.url"):
        load_config(overrides={"integrations.webhook.url": "ftp://x"})
    with pytest.raises(ConfigError, match=r"integrations\.slack"):
        load_config(overrides={"integrations.slack.url": "http://x"})
