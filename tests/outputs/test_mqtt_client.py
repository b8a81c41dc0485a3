"""The MQTT consumer's pure half: URL checks, topics, and turning broker messages
into protocol messages (the broker half runs in test_mqtt.py against mosquitto)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from arcball_hid import wire
from arcball_hid.errors import OutputError
from arcball_hid.mqtt_client import MqttSubscription
from helpers.daemon import ROOT

LINE = wire.encode_orientation(wire.OrientationMessage(device="sim", seq=7, t=1.5, q=(1.0, 0.0, 0.0, 0.0))
                               .to_orientation(), 7)[:-1]


def test_topics_for_all_hosts_or_one():
    assert MqttSubscription.from_url("mqtt://127.0.0.1/lab").topics == ["lab/+/+/state", "lab/+/+/orientation"]
    one = MqttSubscription.from_url("mqtt://127.0.0.1:1884/a/b?host=rig1&protocol=3.1.1")
    assert one.topics == ["a/b/rig1/+/state", "a/b/rig1/+/orientation"]
    assert (one.broker.port, one.broker.protocol) == (1884, "3.1.1")


def test_messages_become_protocol_messages_named_by_host():
    every = MqttSubscription.from_url("mqtt://127.0.0.1/lab")
    item = every.parse("lab/rig1/sim/state", LINE, True)
    assert (item.host, item.device, item.retained) == ("rig1", "sim", True)
    assert item.message.device == "rig1/sim" and item.message.seq == 7 and item.message.q == (1.0, 0.0, 0.0, 0.0)
    one = MqttSubscription.from_url("mqtt://127.0.0.1/lab?host=rig1")
    assert one.parse("lab/rig1/sim/orientation", LINE, False).message.device == "sim"
    for topic, payload in [("lab/rig1/sim/orientation", b"not json"), ("lab/rig1/sim/orientation", b"[1]"),
                           ("lab/rig1/sim/orientation", json.dumps({"type": "orientation"}).encode()),
                           ("lab/rig1/status", b"online"), ("lab/rig1/sim/set", LINE)]:
        assert every.parse(topic, payload, False) is None


@pytest.mark.parametrize("url, why", [("http://x/lab", "not an mqtt://"), ("mqtt://x/lab?bogus=1", "unknown option"),
                                      ("mqtt://x:0x/lab", "Port"), ("mqtt://x/l+b", "bad topic prefix"),
                                      ("mqtt://x/lab?host=a/b", "option host"), ("mqtt://x/lab?ca=/c", "needs TLS")])
def test_bad_urls(url, why):
    with pytest.raises(OutputError, match=why):
        MqttSubscription.from_url(url)


def test_subscribe_from_a_bad_url_exits_2_and_an_absent_broker_exits_1():
    run = lambda url: subprocess.run([sys.executable, "-m", "arcball_hid", "subscribe", "--from", url,  # noqa: E731
                                      "--duration", "5"], capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    bad = run("mqtt://127.0.0.1/lab?nope=1")
    assert bad.returncode == 2 and "unknown option 'nope'" in bad.stderr
    with __import__("socket").socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    absent = run(f"mqtt://u:secret@127.0.0.1:{port}/lab")
    assert absent.returncode == 1 and "refused" in absent.stderr.lower() and "secret" not in absent.stderr
