"""Benchmarks (printed): click-to-keyframes for Generate and Regenerate, and the longest main-thread
stall while a generation runs, driving the operators' start / poll / finish exactly as the modal
timer does (every 20 ms): the longest finishing slice (key writes, history) beside the same
regenerate with every key written in one tick. Run: pytest -m slow tests/addon/test_latency.py -s"""
from __future__ import annotations

import sys
import time

import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402

pytestmark = [pytest.mark.bpy, pytest.mark.slow]
MODULE = "guidedmotion_addon"
PROMPT = "a person walks forward then jumps"
TICK = 0.02


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory, random_model):
    return random_model(tmp_path_factory.mktemp("model"), preset="tiny")


def drive(addon, regenerate: bool):
    """One click, ticked like the modal operator (operators.JobDriver every 20 ms).

    Returns (click-to-keyframes s, longest tick ms, worst tick lateness ms, longest finishing slice
    ms, most main-thread CPU ms of a finishing slice, finishing ticks, longest tick while the model
    runs ms). The CPU time is the slice's own work: on a loaded machine its wall time also counts the
    waits for a core."""
    running, finishing, finishing_cpu, late = [], [], [], []
    t0 = time.perf_counter()
    job = addon.generation.start_generate(bpy.context, regenerate=regenerate)
    driver = addon.driver.JobDriver(job, addon.driver.generate_steps)
    running.append(time.perf_counter() - t0)
    while True:
        want = time.perf_counter() + TICK
        time.sleep(TICK)
        woke, cpu = time.perf_counter(), time.thread_time()
        late.append(woke - want)  # a busy GIL (in-process torch) shows up here
        state = driver.tick(bpy.context)
        took, cpu = time.perf_counter() - woke, time.thread_time() - cpu
        # a tick that started or went on with the finishing generator applies the result on the main thread
        if state is not None or driver._finishing is not None:
            finishing.append(took)
            finishing_cpu.append(cpu)
        else:
            running.append(took)
        if state is not None:
            break
    done = time.perf_counter()
    assert state == "DONE", bpy.context.scene.guidedmotion.error
    ticks = running + finishing
    return (done - t0, 1000 * max(ticks), 1000 * max(late), 1000 * max(finishing), 1000 * max(finishing_cpu),
            len(finishing), 1000 * max(running))


@pytest.mark.parametrize("kind", ["WORKER", "INPROCESS"])
def test_click_to_keyframes_and_main_thread_stall(model_dir, kind, capsys, worker_python):
    if kind == "INPROCESS":
        pytest.importorskip("torch", reason="the in-process backend needs torch in this Python")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon = addon_utils.enable(MODULE, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
    try:
        prefs = bpy.context.preferences.addons[MODULE].preferences
        prefs.backend, prefs.worker_python, prefs.model_dir, prefs.device = kind, str(worker_python), str(model_dir), "CPU"
        settings = bpy.context.scene.guidedmotion
        settings.prompt, settings.seconds = PROMPT, 9.8
        settings.duration_unit = "SECONDS"
        slice_s = addon.generation.FINISH_SLICE_SECONDS
        assert bpy.ops.guidedmotion.parse() == {"FINISHED"}  # warms the backend, as a user's Parse would
        rows = []
        for preset in ("DRAFT", "FINAL"):
            settings.steps_preset = preset
            gen = drive(addon, regenerate=False)
            settings.actions[0].lam *= 0.5
            regen = drive(addon, regenerate=True)
            # the same regenerate with every key written in one tick: the stall the slices remove
            addon.generation.FINISH_SLICE_SECONDS = None
            try:
                whole = drive(addon, regenerate=True)
            finally:
                addon.generation.FINISH_SLICE_SECONDS = slice_s
            rows += [(preset, "Generate", *gen), (preset, "Regenerate", *regen), (preset, "Regen 1-shot", *whole)]
        with capsys.disabled():
            print(f"\n[addon latency] {kind} backend, tiny random model, 196 frames (9.8 s), CPU, 2 shared cores; "
                  f"key slices of {1000 * slice_s:.0f} ms")
            print(f"{'steps':6} {'click':12} {'to keys s':>9} {'max stall ms':>12} {'tick late ms':>12} "
                  f"{'longest finish slice ms':>23} {'its CPU ms':>12} {'finish ticks':>12} {'while running':>13}")
            for preset, what, total, stall, late, keys, keys_cpu, n_keys, polls in rows:
                print(f"{preset:6} {what:12} {total:9.2f} {stall:12.1f} {late:12.1f} {keys:23.1f} {keys_cpu:12.1f} "
                      f"{n_keys:12d} {polls:13.1f}")
        # Timings are printed, not asserted (speed targets live in benchmarks); what is asserted is
        # that every click, driven tick by tick, ends DONE (see drive()).
        assert len(rows) == 6
    finally:
        addon_utils.disable(MODULE, default_set=True)
