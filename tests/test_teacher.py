import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import SimpleNamespace

import pytest

from laviplan.config import ConfigError
from laviplan.data.teacher import (
    EndpointTeacher,
    Question,
    TeacherConfig,
    label_scenes,
    parse_teacher_spec,
    read_qa,
)

QS = [Question(id="a", family="semantic", text="What is ahead?"), Question(id="b", family="driving", text="Turn?")]


class FakeChat(BaseHTTPRequestHandler):
    """OpenAI-compatible fake: fails the first `fail_first` requests with 503, then answers."""

    calls: list = []
    fail_first = 0

    def do_POST(self):  # noqa: N802
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        FakeChat.calls.append(body)
        if len(FakeChat.calls) <= FakeChat.fail_first:
            self.send_response(503)
            self.end_headers()
            return
        text = body["messages"][0]["content"][-1]["text"]
        out = json.dumps({"choices": [{"message": {"role": "assistant", "content": f"echo: {text}"}}]}).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(out)))
        self.end_headers()
        self.wfile.write(out)

    def log_message(self, *args):
        pass


@pytest.fixture
def server():
    FakeChat.calls = []
    FakeChat.fail_first = 0
    srv = ThreadingHTTPServer(("127.0.0.1", 0), FakeChat)
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    yield f"http://127.0.0.1:{srv.server_address[1]}/v1"
    srv.shutdown()
    srv.server_close()


def scenes(n):
    return [SimpleNamespace(token=f"t{i}", speed=float(i)) for i in range(n)]


def template(scene):
    return [(q.id, q.family, q.text, f"{q.id}:{scene.speed}") for q in QS]


def test_template_teacher_and_resume(tmp_path):
    out = tmp_path / "qa.jsonl"
    cfg = TeacherConfig(questions=QS)
    stats = label_scenes(scenes(3), cfg, out, lambda s: None, lambda s: "", template_qa=template)
    assert stats == {"answered": 6, "skipped": 0}
    rows = read_qa(out)
    assert rows[0] == {"token": "t0", "question_id": "a", "family": "semantic", "question": "What is ahead?",
                       "answer": "a:0.0", "teacher": "template"}
    # a killed run leaves a truncated last line; resuming drops it and answers only the rest
    text = out.read_text().splitlines()
    out.write_text("\n".join(text[:3]) + "\n" + text[3][:10])
    calls = []
    stats = label_scenes(scenes(4), cfg, out, lambda s: None, lambda s: "",
                         template_qa=lambda s: calls.append(s.token) or template(s))
    assert stats == {"answered": 5, "skipped": 3}
    assert calls == ["t0", "t1", "t2", "t3"]
    rows = read_qa(out)
    assert len(rows) == 8 and len({(r["token"], r["question_id"]) for r in rows}) == 8


def test_endpoint_teacher_against_local_server(server, tmp_path):
    FakeChat.fail_first = 2  # two 503s, then success: retries with back-off
    img = tmp_path / "x.png"
    img.write_bytes(b"\x89PNG fake")
    cfg = parse_teacher_spec(f"endpoint:{server}@internvl3-78b", ["max_retries=3"])
    cfg.questions = QS
    sleeps = []
    teacher = EndpointTeacher(cfg, sleep=sleeps.append)
    assert teacher.ask("Turn?", img, "Ego speed 5 m/s.") == "echo: Ego speed 5 m/s.\nTurn?"
    assert sleeps == [1.0, 2.0]
    body = FakeChat.calls[-1]
    assert body["model"] == "internvl3-78b"
    assert body["messages"][0]["content"][0]["image_url"]["url"].startswith("data:image/png;base64,")
    out = tmp_path / "qa.jsonl"
    stats = label_scenes(scenes(2), cfg, out, lambda s: img, lambda s: f"speed {s.speed}")
    assert stats["answered"] == 4
    assert {r["teacher"] for r in read_qa(out)} == {"endpoint:internvl3-78b"}


def test_endpoint_gives_up_with_clear_error(server):
    FakeChat.fail_first = 100
    cfg = parse_teacher_spec(f"endpoint:{server}@m", ["max_retries=1"])
    with pytest.raises(RuntimeError, match="failed after 2 tries"):
        EndpointTeacher(cfg, sleep=lambda s: None).ask("q", None, "")


def test_spec_errors():
    with pytest.raises(ConfigError, match="endpoint:<base_url>@<model>"):
        parse_teacher_spec("endpoint:http://x")
    with pytest.raises(ConfigError, match="expected template"):
        parse_teacher_spec("gpt")
    with pytest.raises(ConfigError, match="unique"):
        parse_teacher_spec("template", ["questions=[{id: a, family: semantic, text: x}, {id: a, family: driving, text: y}]"])


def test_template_answers_name_only_what_the_inputs_show():
    """The synth-bev QA counts only agents inside the 64 m picture, and a model teacher is told how
    to read the picture and the prompt's status line, nothing else of the scene."""
    from laviplan.data.advice import BEV_LEGEND, ego_status_text, teacher_context
    from laviplan.data.scenes import Scene
    from laviplan.data.synth.bev import VIEW, generate_scenes

    scenes, _ = generate_scenes(40, seed=5)
    seen_out_of_view = 0
    for d in scenes:
        s = Scene.model_validate(d)
        onc = [a for a in s.agents if a.id.startswith("oncoming")]
        inside = sum(VIEW[0] <= a.poses[0][0] <= VIEW[1] and abs(a.poses[0][1]) <= VIEW[2] for a in onc)
        seen_out_of_view += len(onc) - inside
        traffic = next(q.answer for q in s.qa if q.question == "What is the traffic condition ahead?")
        assert (f"{inside} oncoming vehicle(s)" in traffic) == (inside > 0), (d["token"], traffic)
        assert teacher_context(s) == f"{BEV_LEGEND}\n{ego_status_text(s)}"
    assert seen_out_of_view > 0  # the test has out-of-view agents to leave out
