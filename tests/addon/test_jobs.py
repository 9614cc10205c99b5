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


def test_cancellation_is_recognised_by_type_not_by_name():
    from core.cancel import GenerationCancelled

    import blender_ops.errors

    assert blender_ops.errors.GenerationCancelled is GenerationCancelled  # one class everywhere

    def cancelled(progress, cancel):  # e.g. the worker reported a cancel the event did not see
        raise GenerationCancelled("generation cancelled")

    job = jobs.Job("generate", cancelled).start()
    job.wait(5)
    assert job.state == jobs.CANCELLED

    class Subclassed(GenerationCancelled):
        pass

    job = jobs.Job("generate", lambda p, c: (_ for _ in ()).throw(Subclassed("x"))).start()
    job.wait(5)
    assert job.state == jobs.CANCELLED

    impostor = type("GenerationCancelled", (RuntimeError,), {})  # same name, another class: a failure
    job = jobs.Job("generate", lambda p, c: (_ for _ in ()).throw(impostor("x"))).start()
    job.wait(5)
    assert job.state == jobs.FAILED


def test_core_pipeline_raises_the_same_class():
    pytest.importorskip("torch")
    import core.pipeline
    from core.cancel import GenerationCancelled

    assert core.pipeline.GenerationCancelled is GenerationCancelled


def test_an_unexpected_failure_prints_its_traceback_and_shows_one_line():
    import io

    from guidedmotion_addon.errors import CONSOLE_NOTE, UserError, report_failure

    def deep_in_the_backend(progress, cancel):
        return {}["joints"]

    job = jobs.Job("generate", deep_in_the_backend).start()
    job.wait(5)
    console = io.StringIO()
    line = report_failure(job.error, job.traceback, stream=console)
    assert line == f"Unexpected KeyError: 'joints' {CONSOLE_NOTE}" and "\n" not in line
    printed = console.getvalue()
    assert "Traceback (most recent call last)" in printed and "deep_in_the_backend" in printed
    assert printed.startswith("GuidedMotion: Unexpected KeyError")

    console = io.StringIO()  # raised on this thread: its own traceback is printed
    try:
        int("x")
    except ValueError as exc:
        line = report_failure(exc, stream=console)
    assert line.startswith("Unexpected ValueError: invalid literal") and "test_an_unexpected" in console.getvalue()

    console = io.StringIO()  # the user's own mistake: the message is the whole story, nothing printed
    assert report_failure(UserError("Type a description first"), stream=console) == "Type a description first"
    assert console.getvalue() == ""


def test_a_backend_error_shows_its_first_line_and_prints_the_rest():
    import io

    from blender_ops.errors import BackendError
    from guidedmotion_addon.errors import report_failure

    console = io.StringIO()
    died = BackendError("the worker (/v/bin/python) exited with code 7 during a generate request; it restarts "
                        "on the next request.\nImportError: libfoo.so missing")
    line = report_failure(died, stream=console)
    assert line == ("the worker (/v/bin/python) exited with code 7 during a generate request; it restarts on the "
                    "next request. (details in the system console)")
    assert "libfoo.so missing" in console.getvalue()

    console = io.StringIO()
    failed = BackendError("the worker failed: RuntimeError: boom", details="Traceback ...\n  File \"sampler.py\"")
    assert report_failure(failed, stream=console).startswith("the worker failed: RuntimeError: boom (details")
    assert 'File "sampler.py"' in console.getvalue()


def test_the_addons_copies_of_core_constants_match_the_core():
    """properties.py mirrors a few core constants (the core may be absent from Blender's Python)."""
    pytest.importorskip("torch")
    import core.pipeline
    from core.motion import skeleton
    from guidedmotion_addon import properties

    assert (properties.MODEL_FPS, properties.MAX_MODEL_FRAMES) == (skeleton.FPS, skeleton.MAX_FRAMES)
    assert properties.MAX_VARIANTS == core.pipeline.MAX_VARIANTS
