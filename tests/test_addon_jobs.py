"""The add-on's plain-Python parts: background jobs, the clip library index, names and checks."""
from __future__ import annotations

import threading
import time

import pytest

pytest.importorskip("bpy")
from guidedmotion_addon import jobs, library_index  # noqa: E402
from guidedmotion_addon.generation import take_name  # noqa: E402
from guidedmotion_addon.checks import format_check, precheck  # noqa: E402
from guidedmotion_addon.session import BackendConfig  # noqa: E402


def test_job_reports_progress_and_result():
    gate = threading.Event()

    def work(progress, cancel):
        progress("a", 3, 10)
        gate.wait(5)
        return 42

    job = jobs.Job("generate", work).start()
    deadline = time.time() + 5
    while job.progress.step != 3 and time.time() < deadline:
        time.sleep(0.005)
    assert (job.state, job.progress.level, job.progress.fraction) == (jobs.RUNNING, "a", 0.3)
    gate.set()
    assert job.wait(5)
    assert (job.state, job.result, job.error) == (jobs.DONE, 42, None)
    assert job.elapsed > 0


def test_job_bare_fraction_progress():
    job = jobs.Job("x", lambda progress, cancel: progress(0.5)).start()
    job.wait(5)
    assert (job.progress.step, job.progress.total) == (50, 100)


def test_job_cancel_and_failure_states():
    def watch(progress, cancel):
        while not cancel.wait(0.01):
            pass
        raise type("GenerationCancelled", (Exception,), {})("stopped")

    job = jobs.Job("generate", watch).start()
    job.cancel()
    assert job.wait(5) and job.state == jobs.CANCELLED

    class Boom(RuntimeError):
        pass

    def fail(progress, cancel):
        raise Boom("worker died")

    job = jobs.Job("generate", fail).start()
    job.wait(5)
    assert job.state == jobs.FAILED and isinstance(job.error, Boom) and "worker died" in job.traceback

    # a result that arrives after Cancel is still a cancellation: nothing may be applied
    job = jobs.Job("generate", lambda progress, cancel: cancel.wait(5) and "late").start()
    job.cancel()
    job.wait(5)
    assert job.state == jobs.CANCELLED


def test_slot_runs_one_job_at_a_time():
    slot = jobs.JobSlot()
    gate = threading.Event()
    slot.start("parse", lambda p, c: gate.wait(5), {"prompt": "x"})
    assert slot.busy and slot.context == {"prompt": "x"}
    with pytest.raises(RuntimeError, match="still busy \\(parse\\)"):
        slot.start("generate", lambda p, c: None)
    gate.set()
    slot.job.wait(5)
    assert not slot.busy
    slot.start("generate", lambda p, c: 1).wait(5)
    assert slot.kind == "generate" and slot.job.result == 1
    slot.clear()
    assert slot.job is None and not slot.busy


def _library(tmp_path):
    (tmp_path / "sub").mkdir()
    for name in ["dataset-1_walk_happy_001", "dataset-1_walk_tired_002", "dataset-2_bow_polite_001"]:
        (tmp_path / f"{name}.bvh").write_text("HIERARCHY\n")
    (tmp_path / "sub" / "mocap_07.bvh").write_text("HIERARCHY\n")
    (tmp_path / "sub" / "mocap_07.txt").write_text("a man waves with his right hand#a/DET#0.0#0.0\n")
    (tmp_path / "dataset-2_bow_polite_001.json").write_text('{"content": "greeting", "style": 3}')
    (tmp_path / "notes.txt").write_text("not a clip")
    return library_index.scan(str(tmp_path))


def test_library_scan_reads_names_labels_and_captions(tmp_path):
    clips = _library(tmp_path)
    assert [c.name for c in clips] == ["dataset-1_walk_happy_001", "dataset-1_walk_tired_002",
                                       "dataset-2_bow_polite_001", "mocap_07"]
    assert clips[0].labels == "walk happy"
    assert clips[2].labels == "bow polite greeting"  # the JSON's text values join the file name's words
    assert clips[3].captions == ("a man waves with his right hand",)
    assert clips[3].sentence == "a man waves with his right hand" and clips[0].sentence == "a person walk happy"
    with pytest.raises(FileNotFoundError, match="Library folder not found"):
        library_index.scan(str(tmp_path / "nope"))


def test_library_rank_by_name_and_by_similarity(tmp_path):
    clips = _library(tmp_path)
    ranked = library_index.rank("a person walks happily", clips)
    assert [(c.name, round(s, 2)) for c, s in ranked] == [("dataset-1_walk_happy_001", 1.0),
                                                         ("dataset-1_walk_tired_002", 0.5)]
    assert [c.name for c, _ in library_index.rank("waving", clips)] == ["mocap_07"]
    assert library_index.rank("somersault", clips) == []
    by_meaning = library_index.rank("greet", clips, similarity=[0.1, 0.2, 0.9, 0.3])
    assert [c.name for c, _ in by_meaning][:2] == ["dataset-2_bow_polite_001", "mocap_07"]


def test_take_names_fit_blender():
    assert take_name("a person walks forward", 3) == "GM walks forward #03"
    long = take_name("a person walks forward slowly then turns around and sits down on a low chair", 12)
    assert long.endswith("... #12") and len(long.encode()) <= 63
    assert take_name("a person waves", 1) != take_name("a person waves", 2)


def test_precheck_and_check_formatting(tmp_path):
    assert precheck(BackendConfig(kind="inprocess")) == []
    wrong = precheck(BackendConfig(kind="worker", python=str(tmp_path / "python3")))
    assert len(wrong) == 1 and wrong[0].startswith("Worker Python not found")
    ok, lines = format_check({"backend": "worker", "python": "/v/bin/python", "python_version": "3.11.9",
                              "torch": "2.13.0", "cuda": False, "core": True, "protocol": 1, "pid": 9,
                              "model": {"model": "/m", "device": "cpu", "load_seconds": 2.0}})
    assert ok and lines == ["Python 3.11.9 (/v/bin/python), worker backend", "torch 2.13.0, no CUDA (CPU)",
                            "GuidedMotion core: importable", "Model: /m on cpu"]
    ok, lines = format_check({"python_version": "3.11.9", "torch": None, "core": True,
                              "model": {"ok": False, "message": "config.json missing in /m"}})
    assert not ok and lines[1:] == ["torch: missing (pip install the project's requirements.lock there)",
                                    "GuidedMotion core: importable", "Model: config.json missing in /m"]
