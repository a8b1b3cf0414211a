"""Advisor rows (SIP / DAG builders), template labelling, and the CLI on a small synth-bev set."""

import json
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from laviplan.actions import parse_action
from laviplan.cli import app
from laviplan.config import ConfigError
from laviplan.data.advice import dag_rows, sip_rows, template_qa
from laviplan.data.scenes import read_scenes


@pytest.fixture(scope="module")
def bev(tmp_path_factory):
    from laviplan.data.synth.bev import synth_bev

    out = tmp_path_factory.mktemp("bev")
    synth_bev(out, n=30, seed=3, image_size=64, progress=False)
    qa = out / "qa.jsonl"
    res = CliRunner().invoke(app, ["advisor", "label", "--scenes", str(out / "scenes.jsonl"), "--out", str(qa), "--split", "all"])
    assert res.exit_code == 0, res.output
    return out


def data(bev, **options):
    return SimpleNamespace(annotations=str(bev / "scenes.jsonl"), images_root=None,
                           options={"qa": str(bev / "qa.jsonl"), **options})


def test_template_qa_matches_scene_ground_truth(bev):
    scene = read_scenes(bev / "scenes.jsonl")[0]
    qa = template_qa(scene)
    ids = [q[0] for q in qa]
    assert "traffic_ahead" in ids and ids[-1] == "next_action"
    assert parse_action(qa[-1][3]) == parse_action(scene.primitive)


def test_label_is_resumable_via_cli(bev):
    res = CliRunner().invoke(app, ["advisor", "label", "--scenes", str(bev / "scenes.jsonl"),
                                   "--out", str(bev / "qa.jsonl"), "--split", "all"])
    assert res.exit_code == 0 and " 0 answered" in res.output


def test_sip_rows(bev):
    rows = sip_rows(data(bev, scene_split="train"), seed=0)
    scenes = [s for s in read_scenes(bev / "scenes.jsonl") if s.split == "train"]
    decisions = [r for r in rows if r["id"].endswith("/decision")]
    assert len(decisions) == len(scenes)
    d = decisions[0]
    assert d["prompt"][0]["content"][0] == {"type": "image"}
    target = d["completion"][0]["content"]
    assert target.startswith("<think>") and target.endswith("</answer>")
    token = d["id"].split("/")[0]
    scene = next(s for s in scenes if s.token == token)
    assert parse_action(target) == parse_action(scene.primitive)
    qa_rows = [r for r in rows if not r["id"].endswith("/decision")]
    train = {s.token for s in scenes}
    assert len(qa_rows) == sum(json.loads(x)["token"] in train for x in open(bev / "qa.jsonl"))
    assert all(r["source_id"] == r["id"].split("/")[0] for r in rows)  # the scene, for the overlap check
    assert all((bev / "images").exists() and r["images"][0].endswith(".png") for r in rows)


def test_sip_qa_rows_without_the_status_line(bev):
    """qa_status=false: a QA row's prompt is the picture and the question alone (nothing in the text tells
    one scene from another); decision rows keep their prompt; the targets are unchanged."""
    with_status = sip_rows(data(bev, scene_split="train", qa_questions=["stop"]), seed=0)
    bare = sip_rows(data(bev, scene_split="train", qa_questions=["stop"], qa_status=False), seed=0)
    assert [r["id"] for r in bare] == [r["id"] for r in with_status]
    assert [r["completion"] for r in bare] == [r["completion"] for r in with_status]
    qa = [(a, b) for a, b in zip(with_status, bare) if a["id"].endswith("/stop")]
    assert qa and all(a["prompt"][0]["content"][1]["text"].startswith("Ego speed") for a, _ in qa)
    assert {b["prompt"][0]["content"][1]["text"] for _, b in qa} == {"Should the ego vehicle stop? Why?"}
    assert all(b["prompt"][0]["content"][0] == {"type": "image"} for _, b in qa)
    decisions = [(a, b) for a, b in zip(with_status, bare) if a["id"].endswith("/decision")]
    assert decisions and all(a["prompt"] == b["prompt"] for a, b in decisions)


def test_decision_balance_repeats_the_rarer_primitives(bev):
    """decision_balance: each decision row appears round((n_max / n_c) ** balance) times (at most
    decision_max_repeat), by its teacher primitive; the copies are the same row under new ids."""
    from collections import Counter

    from laviplan.actions import format_action

    plain = sip_rows(data(bev, scene_split="train", qa_rows=False), seed=0)
    labels = Counter(format_action(parse_action(r["completion"][0]["content"])) for r in plain)
    assert len(labels) >= 3 and len(set(labels.values())) >= 2  # the fixture has rarer and commoner classes
    top = max(labels.values())
    balanced = sip_rows(data(bev, scene_split="train", qa_rows=False, decision_balance=1.0, decision_max_repeat=3), seed=0)
    want = sum(n * min(3, max(1, round(top / n))) for n in labels.values())
    assert len(balanced) == want > len(plain)
    assert len({r["id"] for r in balanced}) == len(balanced)
    by_id = {r["id"]: r for r in plain}
    for r in balanced:
        base = by_id[r["id"].split("#")[0]]
        assert {k: v for k, v in r.items() if k != "id"} == {k: v for k, v in base.items() if k != "id"}
    common = labels.most_common(1)[0][0]
    assert all("#" not in r["id"] for r in balanced
               if format_action(parse_action(r["completion"][0]["content"])) == common)
    assert sip_rows(data(bev, scene_split="train", qa_rows=False, decision_balance=0.0), seed=0) == plain


def test_dag_rows_carry_the_expert_primitive(bev):
    rows = dag_rows(data(bev, scene_split="train"), seed=0)
    scenes = {s.token: s for s in read_scenes(bev / "scenes.jsonl") if s.split == "train"}
    assert {r["id"] for r in rows} == set(scenes)
    assert all(r["primitive"] == scenes[r["id"]].primitive for r in rows)
    assert "completion" not in rows[0]


def test_sip_dag_and_test_scenes_never_meet(bev):
    """SIP on the SIP pool, DAG on the DAG pool (by default), test scenes in neither; the pools come
    from a sha256 of the token, so they do not move when scenes are added or reordered."""
    from laviplan.data.advice import scene_pool, select_scenes
    from laviplan.data.splits import split_unit
    from laviplan.train.rows import row_ids

    scenes = read_scenes(bev / "scenes.jsonl")
    sip = set(row_ids(sip_rows(data(bev), seed=0)))
    dag = set(row_ids(dag_rows(data(bev), seed=0)))
    test = {s.token for s in scenes if s.split == "test"}
    held = {s.token for s in scenes if s.split in ("val", "test")}
    assert sip and dag and test and not sip & dag and not (sip | dag) & held
    assert sip == {s.token for s in scenes if s.split == "train" and split_unit(s.token) < 0.8}
    assert sip | dag == {s.token for s in scenes if s.split == "train"}
    # other seeds and fractions never move a held-out scene into a pool; the pools are nested
    assert not {r["id"] for r in dag_rows(data(bev, sip_fraction=0.5), seed=7)} & held
    assert {s.token for s in select_scenes(scenes[::-1], "sip")} == sip
    assert all(scene_pool(s) in ("sip", "dag") for s in scenes if s.token in sip | dag)
    for bad in ("test", "all"):
        with pytest.raises(ConfigError, match="data.options.scene_split"):
            dag_rows(data(bev, scene_split=bad), seed=0)
        with pytest.raises(ConfigError, match="data.options.scene_split"):
            sip_rows(data(bev, scene_split=bad), seed=0)


def test_the_frames_of_one_drive_share_a_pool():
    """With a ``log_name`` (NAVSIM logs, synth-bev follow-up frames) the pool is the drive's, so no
    drive is split between the SIP and the DAG rows."""
    from laviplan.data.advice import scene_pool
    from laviplan.data.scenes import Scene, example_scene_dict
    from laviplan.data.splits import split_unit

    frames = [Scene.model_validate({**example_scene_dict(), "token": f"f{i}", "log_name": "drive-3"}) for i in range(20)]
    expected = "sip" if split_unit("drive-3") < 0.8 else "dag"
    assert {scene_pool(f) for f in frames} == {expected}
    singles = [Scene.model_validate({**example_scene_dict(), "token": f"f{i}"}) for i in range(20)]
    assert {scene_pool(f) for f in singles} == {"sip", "dag"}  # by token: these 20 fall in both pools


def test_dag_refuses_scenes_the_sip_model_trained_on(bev, tmp_path):
    """``laviplan rft`` with a DAG config: prompts that are SIP scenes -> exit 2 naming the count,
    before any model loads; the shipped pools pass."""
    from laviplan.train.provenance import check_prompt_overlap, train_ids_record, write_train_ids
    from laviplan.train.rows import row_ids
    from laviplan.train.sections import DataSection

    sip_model = tmp_path / "sip_final"
    sip_model.mkdir()
    (sip_model / "config.json").write_text("{}")  # a model folder; nothing is loaded before the check
    sip_ids = row_ids(sip_rows(data(bev, scene_split="train"), seed=0))  # SIP trained on every train scene
    section = DataSection(builder="advice_sip", annotations=str(bev / "scenes.jsonl"), images_root=None,
                          val_annotations=None, split="sft", options={})
    write_train_ids(sip_model, train_ids_record(sip_ids, stage="sft", data=section))
    n_dag = len(dag_rows(data(bev), seed=0))
    args = ["rft", "--config", "configs/advice/tiny_dag.yaml", f"model.name_or_path={sip_model}",
            f"data.annotations={bev / 'scenes.jsonl'}", f"output_dir={tmp_path / 'dag'}"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    assert f"{n_dag} of the {n_dag} prompt rows" in res.output and "data.allow_overlap" in res.output
    assert not (tmp_path / "dag").exists()  # refused before a run dir exists
    # SIP on its own pool (the shipped tiny_sip.yaml): the default DAG pool does not overlap
    write_train_ids(sip_model, train_ids_record(row_ids(sip_rows(data(bev), seed=0)), stage="sft", data=section))
    assert check_prompt_overlap(row_ids(dag_rows(data(bev), seed=0)), str(sip_model), allow=False)["overlap"] == 0


def test_bad_options_name_the_key(bev):
    with pytest.raises(ConfigError, match="data.options.scene_splt"):
        sip_rows(data(bev, scene_splt="train"), seed=0)
    with pytest.raises(ConfigError, match="data.options.qa: file not found"):
        sip_rows(SimpleNamespace(annotations=str(bev / "scenes.jsonl"), images_root=None, options={"qa": "/nope.jsonl"}), 0)
    with pytest.raises(ConfigError, match="scenes file not found"):
        dag_rows(SimpleNamespace(annotations="/nope.jsonl", images_root=None, options={}), 0)


def test_eval_advice_from_predictions_file(bev, tmp_path):
    scenes = [s for s in read_scenes(bev / "scenes.jsonl") if s.split == "train"]
    preds = tmp_path / "p.jsonl"
    lines = [{"token": s.token, "primitive": s.primitive if i % 2 == 0 else "<Left, Stop>"} for i, s in enumerate(scenes)]
    preds.write_text("\n".join(json.dumps(x) for x in lines))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["eval", "advice", "--scenes", str(bev / "scenes.jsonl"), "--predictions", str(preds),
                                   "--split", "train", "--output", str(out)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    expected = sum(1 for i, s in enumerate(scenes) if i % 2 == 0 or s.primitive == "<Left, Stop>") / len(scenes)
    assert m["all_match"] == pytest.approx(expected)
    assert (out / "confusion.png").stat().st_size > 0 and (out / "predictions.jsonl").exists()
    # a missing token is an error naming it
    preds.write_text("\n".join(json.dumps(x) for x in lines[1:]))
    res = CliRunner().invoke(app, ["eval", "advice", "--scenes", str(bev / "scenes.jsonl"), "--predictions", str(preds),
                                   "--split", "train", "--output", str(out)])
    assert res.exit_code == 2 and scenes[0].token in res.output


def test_demo_advice_stage_end_to_end_and_rerunnable(tmp_path):
    """The quick advice stage (SIP -> DAG regex / BAR -> eval) over a previous run's leftovers."""
    stale = tmp_path / "advice" / "sip"
    stale.mkdir(parents=True)
    (stale / "config.yaml").write_text("from an earlier run\n")  # a re-run must not be refused
    res = CliRunner().invoke(app, ["demo", "--out", str(tmp_path), "--stage", "advice", "--stage", "planner"])
    assert res.exit_code == 0, res.output
    full = json.loads((tmp_path / "summary.json").read_text())
    summary = full["advice"]
    for key in ("sip", "dag_regex", "dag_bar"):
        assert 0.0 <= summary[key]["all_match"] <= 1.0 and summary[key]["n"] > 0
    assert summary["diagnostics"]["dag_bar"]["steps"] == summary["budget"]["dag_steps"]
    assert (tmp_path / "advice" / "table.md").exists() and (tmp_path / "advice" / "confusion_dag_bar.png").exists()
    # the joint table: the advisor of the same scene set answers the planner's test scenes
    joint = full["joint"]
    assert set(joint) == {"none", "advisor", "expert"}
    assert all(set(joint[a]) == {"reference", "reference_same_steps", "rft", "rft_pdms"} for a in joint)
    diag = full["planner"]["diagnostics"]
    assert diag["claims_advice"] == "advisor" and set(diag["claims"]) == {
        "reference_same_steps vs reference", "rft vs reference_same_steps", "rft_pdms vs reference_same_steps"}
    for arm in ("rft", "rft_pdms", "reference_same_steps"):  # step 0 and the last: a slope with its interval
        trend = diag["trends"][arm]["track/reward"]
        assert trend["ci95"][0] <= trend["slope"] <= trend["ci95"][1]
    assert set(diag["sampler_pdms"]) == {"rft", "rft_pdms"} and diag["pretrain"]["stopped_step"] > 0
    assert summary["scenes"] == str(tmp_path / "scenes" / "scenes.jsonl")
    # the quick stage runs the curriculum, then keeps its vision tower frozen in SIP and DAG
    from safetensors.torch import load_file

    def tower(folder):
        return {k: v for k, v in load_file(str(folder / "model.safetensors")).items() if "visual" in k}

    tiny, taught = tower(tmp_path / "advice" / "tiny"), tower(tmp_path / "advice" / "curriculum" / "final")
    assert taught and any(not (taught[k] == tiny[k]).all() for k in taught)  # the curriculum trained the tower
    for arm in ("sip", "dag_bar"):
        after = tower(tmp_path / "advice" / arm / "final")
        assert all((after[k] == taught[k]).all() for k in taught), arm
    # ... to its criterion: the quick stop loss (1e3) is met at the first check (step 2 of at most 6),
    # on held-out SIP-pool scenes the curriculum never trained on
    cur = summary["curriculum"]
    assert cur["stopped_at"] == cur["steps"] == 2 and cur["cap"] == 6 and 0 < cur["heldout_rows"] <= 4
    assert [h["step"] for h in cur["heldout"]] == [2] and 0 < cur["heldout"][0]["heldout/loss"] < 1e3
    trained = set(json.loads((tmp_path / "advice" / "curriculum" / "train_ids.json").read_text())["ids"])
    assert trained and not trained & set(cur["heldout_scenes"])
