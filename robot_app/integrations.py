"""Alerts beyond Zenoh: MQTT with Home Assistant discovery, and a webhook.

Both are fed from the robot's SQLite alert outbox, not from live messages:
:class:`AlertForwarder` asks the outbox which alerts (and which
acknowledgements) each channel has not been told yet, delivers them, and
records the delivery, so a broker or a web server that is down, or a robot
that restarts, loses nothing: delivery is retried with a growing delay until
it succeeds. An acknowledgement made on either channel (Home Assistant's
"Acknowledge" button, a webhook receiver answering ``{"acknowledged": true}``)
flows back: it is stored in the outbox and published on Zenoh's ``alert/ack``,
which stops the robot's resending and shows in every monitor.

MQTT uses ``paho-mqtt`` (the Eclipse client Home Assistant's own integration
documents); the webhook is one ``urllib`` POST, which needs no library.

Configured in the robot config::

    integrations:
      mqtt: {host: 127.0.0.1, port: 1883}
      webhook: {url: https://example.org/hook, token: SECRET}
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
import urllib.error
import urllib.request
from typing import Any, Protocol

from pydantic import Field

from interfaces.messages import Alert
from interfaces.validation import Document, StrictBool, StrictFloat, StrictInt, StrictStr
from skills.alert import ACKED, RAISED, Outbox

log = logging.getLogger(__name__)


class DeliveryError(Exception):
    """This attempt failed; the forwarder will try again later."""


class AckCallback(Protocol):
    def __call__(self, alert_id: str, by: str) -> None: ...


class Sink(Protocol):
    name: str

    def deliver(self, alert: Alert, event: str, acked_by: str, class_active: bool) -> bool:
        """Deliver one event; True if the receiver acknowledged the alert in its answer."""
        ...

    def close(self) -> None: ...


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9_]+", "_", text.lower()).strip("_") or "unknown"


def alert_document(alert: Alert, with_image: bool) -> dict[str, Any]:
    doc = {
        "alert_id": alert.alert_id,
        "robot_id": alert.robot_id,
        "emergency_class": alert.emergency_class,
        "room": alert.room,
        "position": list(alert.position),
        "confidence": alert.confidence,
        "reasoning": alert.reasoning,
        "t": alert.t,
        "trigger_label": alert.trigger_label,
    }
    if with_image and alert.image_jpeg_b64:
        doc["image_jpeg_b64"] = alert.image_jpeg_b64
    return doc


# --- MQTT ---------------------------------------------------------------------------


class MqttSettings(Document):
    host: StrictStr = Field(default="127.0.0.1", min_length=1, max_length=253)
    """The broker."""
    port: StrictInt = Field(default=1883, ge=1, le=65535)
    username: StrictStr = ""
    password: StrictStr = ""
    tls: StrictBool = False
    """TLS to the broker, checked against the system's CA certificates."""
    base_topic: StrictStr = Field(default="homeemergency", pattern=r"^[A-Za-z0-9_\-/]+$")
    """Topics go under ``<base_topic>/<robot_id>/``."""
    discovery_prefix: StrictStr = Field(default="homeassistant", pattern=r"^[A-Za-z0-9_\-/]+$")
    """Home Assistant reads discovery documents under this prefix."""
    classes: tuple[StrictStr, ...] = ("fall", "fire")
    """Binary sensors announced at start; an alert of another class adds its own."""
    publish_timeout_s: StrictFloat = Field(default=5.0, gt=0, le=60)
    """How long the broker has to confirm a publish (QoS 1)."""
    keepalive_s: StrictInt = Field(default=30, ge=5, le=3600)


class MqttSink:
    """Publishes alerts to an MQTT broker the way Home Assistant discovers them.

    Per emergency class a ``binary_sensor`` (device class ``safety``: ON while an
    alert of that class is unacknowledged, with the alert as attributes), a
    ``camera`` showing the last alert's image, and a ``button`` that
    acknowledges the active alerts. Everything is retained, so Home Assistant
    restarting later still sees the state; the robot's availability is a
    retained ``online`` with an ``offline`` last will.
    """

    name = "mqtt"

    def __init__(self, settings: MqttSettings, robot_id: str, on_ack: AckCallback) -> None:
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion

        self.settings = settings
        self.robot_id = robot_id
        self.on_ack = on_ack
        self.base = f"{settings.base_topic}/{robot_id}"
        self.node = f"home_emergency_{_slug(robot_id)}"
        self.availability = f"{self.base}/status"
        self.ack_topic = f"{self.base}/alert/ack/set"
        self.image_topic = f"{self.base}/alert/image"
        self._announced: set[str] = set()
        self._lock = threading.Lock()
        client = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            client_id=f"home-emergency-{robot_id}",
            protocol=mqtt.MQTTv311,
        )
        if settings.username:
            client.username_pw_set(settings.username, settings.password or None)
        if settings.tls:
            client.tls_set()
        client.will_set(self.availability, "offline", qos=1, retain=True)
        client.reconnect_delay_set(min_delay=1, max_delay=30)
        client.on_connect = self._on_connect
        client.on_message = self._on_message
        self.client = client
        # connect_async + loop_start: a broker that is down now is retried in the
        # background; deliveries fail (and are retried) until it is up.
        client.connect_async(settings.host, settings.port, keepalive=settings.keepalive_s)
        client.loop_start()

    # paho calls these on its network thread.
    def _on_connect(self, client: Any, userdata: Any, flags: Any, reason: Any, props: Any) -> None:
        if reason.is_failure:
            log.warning("mqtt: broker refused the connection: %s", reason)
            return
        log.info("mqtt: connected to %s:%d", self.settings.host, self.settings.port)
        with self._lock:
            self._announced.clear()
        client.subscribe(self.ack_topic, qos=1)
        client.publish(self.availability, "online", qos=1, retain=True)
        for cls in self.settings.classes:
            self._announce(cls)
        self._announce_common()

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        text = msg.payload.decode("utf-8", "replace").strip()
        try:
            doc = json.loads(text)
            alert_id = str(doc.get("alert_id", "")) if isinstance(doc, dict) else str(doc)
        except ValueError:
            alert_id = text
        self.on_ack(alert_id or "all", "mqtt")

    def _device(self) -> dict[str, Any]:
        return {
            "identifiers": [self.node],
            "name": f"HomeEmergency {self.robot_id}",
            "manufacturer": "HomeEmergency",
            "model": "home emergency robot",
        }

    def _config(self, component: str, object_id: str, doc: dict[str, Any]) -> None:
        doc = {
            "unique_id": f"{self.node}_{object_id}",
            "object_id": f"{self.node}_{object_id}",
            "availability_topic": self.availability,
            "device": self._device(),
            **doc,
        }
        topic = f"{self.settings.discovery_prefix}/{component}/{self.node}/{object_id}/config"
        self.client.publish(topic, json.dumps(doc), qos=1, retain=True)

    def _announce(self, emergency_class: str) -> None:
        cls = _slug(emergency_class)
        with self._lock:
            if cls in self._announced:
                return
            self._announced.add(cls)
        self._config(
            "binary_sensor",
            cls,
            {
                "name": f"{emergency_class.capitalize()} emergency",
                "device_class": "safety",
                "state_topic": f"{self.base}/{cls}/state",
                "json_attributes_topic": f"{self.base}/{cls}/attributes",
                "payload_on": "ON",
                "payload_off": "OFF",
            },
        )

    def _announce_common(self) -> None:
        self._config("camera", "alert_image", {"name": "Alert image", "topic": self.image_topic})
        self._config(
            "button",
            "acknowledge",
            {
                "name": "Acknowledge alerts",
                "command_topic": self.ack_topic,
                "payload_press": "all",
            },
        )

    def _publish(self, topic: str, payload: bytes | str, retain: bool = True) -> None:
        import paho.mqtt.client as mqtt

        info = self.client.publish(topic, payload, qos=1, retain=retain)
        if info.rc != mqtt.MQTT_ERR_SUCCESS:
            raise DeliveryError(f"mqtt: publish to {topic} failed ({mqtt.error_string(info.rc)})")
        try:
            info.wait_for_publish(timeout=self.settings.publish_timeout_s)
        except RuntimeError as exc:  # paho: the message was dropped (disconnected)
            raise DeliveryError(f"mqtt: {exc}") from exc
        if not info.is_published():
            raise DeliveryError(f"mqtt: broker did not confirm {topic} in time")

    def deliver(self, alert: Alert, event: str, acked_by: str, class_active: bool) -> bool:
        if not self.client.is_connected():
            where = f"{self.settings.host}:{self.settings.port}"
            raise DeliveryError(f"mqtt: not connected to the broker at {where}")
        import base64

        cls = _slug(alert.emergency_class)
        self._announce(alert.emergency_class)
        doc = alert_document(alert, with_image=False)
        if event == RAISED:
            doc["state"] = "active"
            self._publish(f"{self.base}/{cls}/attributes", json.dumps(doc))
            if alert.image_jpeg_b64:
                self._publish(self.image_topic, base64.b64decode(alert.image_jpeg_b64))
            self._publish(f"{self.base}/{cls}/state", "ON")
            self._publish(f"{self.base}/alert", json.dumps(doc), retain=False)
        else:
            doc["state"] = f"acknowledged by {acked_by or 'someone'}"
            self._publish(f"{self.base}/{cls}/attributes", json.dumps(doc))
            # Another alert of the same class still open keeps the sensor on.
            self._publish(f"{self.base}/{cls}/state", "ON" if class_active else "OFF")
        return False

    def close(self) -> None:
        try:
            if self.client.is_connected():
                self._publish(self.availability, "offline")
        except DeliveryError:
            pass
        self.client.disconnect()
        self.client.loop_stop()


# --- webhook ------------------------------------------------------------------------


class WebhookSettings(Document):
    url: StrictStr = Field(default="", pattern=r"^https?://[^/\s]+")
    """Where each alert and acknowledgement is POSTed."""
    token: StrictStr = ""
    """Sent as ``Authorization: Bearer <token>`` when set."""
    timeout_s: StrictFloat = Field(default=5.0, gt=0, le=120)
    include_image: StrictBool = True
    """The alert's JPEG, base64, in the body."""
    headers: dict[StrictStr, StrictStr] = {}
    """Added to every request."""


class IntegrationsSettings(Document):
    """Alerts beyond Zenoh (``docs/monitoring.md``); both off unless given."""

    mqtt: MqttSettings | None = None
    """MQTT with Home Assistant discovery."""
    webhook: WebhookSettings | None = None
    """An HTTP POST per alert and acknowledgement."""


class WebhookSink:
    """POSTs each alert and each acknowledgement as JSON.

    A 2xx answer counts as delivered; anything else (or no answer) is retried.
    The ``Idempotency-Key`` header is the same on every retry of one event, so
    a receiver that got an attempt whose answer was lost can drop the copy. A
    receiver answering ``{"acknowledged": true}`` acknowledges the alert.
    """

    name = "webhook"

    def __init__(self, settings: WebhookSettings) -> None:
        self.settings = settings

    def deliver(self, alert: Alert, event: str, acked_by: str, class_active: bool) -> bool:
        body = {
            "event": "alert" if event == RAISED else "acknowledged",
            "alert": alert_document(alert, with_image=self.settings.include_image),
        }
        if event == ACKED:
            body["acked_by"] = acked_by
        headers = {
            "Content-Type": "application/json",
            "User-Agent": "home-emergency",
            "Idempotency-Key": f"{alert.alert_id}:{event}",
            **self.settings.headers,
        }
        if self.settings.token:
            headers["Authorization"] = f"Bearer {self.settings.token}"
        req = urllib.request.Request(
            self.settings.url, data=json.dumps(body).encode(), headers=headers, method="POST"
        )
        try:
            with urllib.request.urlopen(req, timeout=self.settings.timeout_s) as resp:
                answer = resp.read(65536)
        except urllib.error.HTTPError as exc:
            raise DeliveryError(f"webhook: {self.settings.url} answered {exc.code}") from None
        except (urllib.error.URLError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            raise DeliveryError(f"webhook: {self.settings.url}: {reason}") from None
        try:
            doc = json.loads(answer) if answer else {}
        except ValueError:
            return False
        return isinstance(doc, dict) and doc.get("acknowledged") is True

    def close(self) -> None:
        pass


# --- the forwarder ------------------------------------------------------------------


class AlertForwarder:
    """Delivers the outbox's alerts and acknowledgements to every sink, retrying."""

    def __init__(
        self,
        outbox: Outbox,
        sinks: list[Sink],
        on_ack: AckCallback | None = None,
        poll_s: float = 0.5,
        max_retry_s: float = 60.0,
        max_age_s: float = 7 * 24 * 3600.0,
        start: bool = True,
    ) -> None:
        self.outbox = outbox
        self.sinks = sinks
        self.on_ack = on_ack
        self.poll_s = poll_s
        self.max_retry_s = max_retry_s
        self.max_age_s = max_age_s
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="alert-forwarder", daemon=True)
        if start:
            self._thread.start()

    def wake(self) -> None:
        self._wake.set()

    def acknowledge(self, alert_id: str, by: str) -> None:
        """An acknowledgement from outside Zenoh (a sink): store it, tell the robot."""
        ids = [a.alert_id for a in self.outbox.pending()] if alert_id == "all" else [alert_id]
        for i in ids:
            if self.outbox.ack(i, by, role=f"integration:{by}"):
                log.info("alert %s acknowledged by %s", i, by)
            if self.on_ack is not None:
                self.on_ack(i, by)
        self.wake()

    def run_once(self) -> int:
        """One pass over every sink; returns how many events were delivered."""
        done = 0
        now = time.time()
        for sink in self.sinks:
            for alert, event, acked_by in self.outbox.due(sink.name, now, self.max_age_s):
                if self._stop.is_set():
                    return done
                active = alert.emergency_class in self.outbox.active_classes()
                try:
                    acked = sink.deliver(alert, event, acked_by, active)
                except DeliveryError as exc:
                    # 1 s, 2 s, 4 s … up to max_retry_s between attempts.
                    attempts, delay = self.outbox.failed(
                        alert.alert_id, sink.name, event, str(exc), 1.0, self.max_retry_s
                    )
                    log.warning("%s (attempt %d; next in %.0f s)", exc, attempts, delay)
                    break  # the sink is down: the rest waits for the next pass
                self.outbox.delivered(alert.alert_id, sink.name, event)
                done += 1
                if acked and event == RAISED:
                    self.acknowledge(alert.alert_id, sink.name)
        return done

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.run_once()
            except Exception:  # a bug here must not stop deliveries for good
                log.exception("alert forwarder pass failed")
            self._wake.wait(self.poll_s)
            self._wake.clear()

    def close(self) -> None:
        """Stop; what is due is offered once more first (an alert raised just before
        a shutdown), and whatever fails stays in the outbox for the next start."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)
        self._stop.clear()
        try:
            self.run_once()
        except Exception:
            log.exception("last alert forwarding pass failed")
        self._stop.set()
        for sink in self.sinks:
            try:
                sink.close()
            except Exception:
                log.exception("closing %s failed", sink.name)


# --- wiring: from the robot config ------------------------------------------------


def from_config(
    settings: IntegrationsSettings, robot_id: str, outbox: Outbox, on_ack: AckCallback | None
) -> AlertForwarder | None:
    """The forwarder for the config's ``integrations`` section (None when it names none)."""
    holder: list[AlertForwarder] = []

    def ack(alert_id: str, by: str) -> None:
        holder[0].acknowledge(alert_id, by)

    sinks: list[Sink] = []
    if settings.mqtt is not None:
        sinks.append(MqttSink(settings.mqtt, robot_id, ack))
    if settings.webhook is not None:
        sinks.append(WebhookSink(settings.webhook))
    if not sinks:
        return None
    forwarder = AlertForwarder(outbox, sinks, on_ack)
    holder.append(forwarder)
    return forwarder
