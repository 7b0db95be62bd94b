"""The Rasa NLU contract (its documented ``POST /model/parse``), against a local HTTP server
answering that shape, not a live Rasa; and the bridge's use of it: parsed off the input path, the
keyword rules' fallback when it fails."""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, ClassVar

import msgspec
import pytest
from radrv.runtime import keys
from radrv.runtime.config import load_config
from radrv.runtime.messages import Utterance
from radrv.runtime.rasa import NluError, RasaNlu

pytest.importorskip("rosbags", reason="the bridge's codec encodes CDR")

ANSWER = {"text": "it is stuck at my elbow", "intent": {"name": "cannot_help", "confidence": 0.91},
          "entities": [{"entity": "body_part", "value": "elbow", "start": 16, "end": 21,
                        "extractor": "DIETClassifier"}],
          "intent_ranking": [{"name": "cannot_help", "confidence": 0.91},
                             {"name": "help_given", "confidence": 0.05}]}


class Rasa(BaseHTTPRequestHandler):
    """Answers as a Rasa server's /model/parse does; ``mode`` makes it slow or wrong."""

    mode = "ok"
    asked: ClassVar[list[tuple[str, Any]]] = []

    def do_POST(self) -> None:
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        Rasa.asked.append((self.path, body))
        if Rasa.mode == "slow":
            time.sleep(1.0)
        answer = {"unexpected": True} if Rasa.mode == "wrong" else {**ANSWER, "text": body["text"]}
        data = json.dumps(answer).encode()
        self.send_response(500 if Rasa.mode == "error" else 200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        with contextlib.suppress(BrokenPipeError):  # the client gave up waiting (the slow mode)
            self.wfile.write(data)

    def log_message(self, *_args: Any) -> None:
        pass


@pytest.fixture
def rasa() -> Iterator[str]:
    server = ThreadingHTTPServer(("127.0.0.1", 0), Rasa)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    Rasa.mode, Rasa.asked = "ok", []
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


def test_the_documented_parse_contract(rasa: str) -> None:
    intent, entities = RasaNlu(rasa).parse("it is stuck at my elbow")
    assert Rasa.asked == [("/model/parse", {"text": "it is stuck at my elbow"})]
    assert intent is not None and (intent.name, intent.confidence) == ("cannot_help", 0.91)
    assert [(e.entity, e.value, e.start, e.end) for e in entities] == [("body_part", "elbow", 16, 21)]
    for mode, reason in (("slow", "timed out"), ("wrong", "not a Rasa parse result"),
                         ("error", "HTTP 500 Internal Server Error")):
        Rasa.mode = mode
        with pytest.raises(NluError, match=reason):
            RasaNlu(rasa, timeout_s=0.2).parse("hello")
    with pytest.raises(NluError, match="Connection refused"):
        RasaNlu("http://127.0.0.1:9", timeout_s=0.2).parse("hello")


def test_the_bridge_parses_plain_text_off_the_input_path_and_falls_back(rasa: str) -> None:
    from radrv.services.pipeline import Options, Pipeline

    cfg = load_config(None)
    ros = msgspec.structs.replace(cfg.ros, rasa_url=rasa, rasa_timeout_s=0.2)
    cfg = msgspec.structs.replace(cfg, ros=ros)
    robot = Pipeline(cfg, Options(ros=True)).processor("controller", "r1")
    bridge = Pipeline(cfg, Options()).processor("bridge", "r1")
    now = time.time_ns()
    said = Utterance(robot="r1", stamp_ns=now, text="it is stuck at my elbow")
    [route] = [r for r in robot.codec.map.inputs if r.topic == keys.UTTERANCE]
    sample = robot.codec.sample(route, said)
    assert bridge.handle_raw(sample.key, sample.payload, sample.attachment, now) == []  # offloaded
    [job] = bridge.offload()
    [(topic, parsed)] = job()
    assert topic == keys.UTTERANCE and parsed.intent.name == "cannot_help"
    assert parsed.entities[0].value == "elbow"
    assert parsed.text == said.text and parsed.stamp_ns == now
    Rasa.mode = "slow"
    bridge.handle_raw(sample.key, sample.payload, sample.attachment, now)
    [job] = bridge.offload()
    assert job() == [(keys.UTTERANCE, said)]  # as it came: the keyword rules read it
    [notice] = bridge.notices()
    assert "NLU failed" in notice and "timed out" in notice
    assert bridge.snapshot()["nlu"] == {"parsed": 1, "failed": 1}
