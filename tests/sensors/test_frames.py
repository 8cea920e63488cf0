"""A Ctrl-C while a SAPIEN frame is in flight is raised once the frame is read, and the scene then
closes cleanly. Before, a Ctrl-C between `take_picture` and reading the picture made the scene's
close crash the process (SIGSEGV in Scene.__del__: 2 of 3 runs of the script below)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from visreach.core.signals import held

HERE = Path(__file__).resolve().parent

SCRIPT = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    sys.path.insert(0, {here!r})
    from test_sapien_runway import make
    from visreach.plugins.sensors.sapien_runway import scene

    real = scene.picture

    def read_after_a_ctrl_c(camera, sky):  # the Ctrl-C lands after take_picture, before the read
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):
            pass
        return real(camera, sky)

    states = np.array([[0.0, 120.0, 0.0], [1.0, 130.0, 5.0]])
    for attempt in range(2):
        sensor = make()
        sensor.observe(states)
        scene.picture = read_after_a_ctrl_c
        try:
            sensor.observe(states)
            print("not interrupted")
        except KeyboardInterrupt:
            print("interrupted")
        scene.picture = real
        sensor.close()
        print("closed", flush=True)
""")


def test_a_ctrl_c_mid_frame_stops_the_render_and_the_scene_closes_cleanly():
    r = subprocess.run([sys.executable, "-c", SCRIPT.format(here=str(HERE))], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, (r.returncode, r.stdout, r.stderr[-2000:])
    assert r.stdout.split() == ["interrupted", "closed"] * 2


def _spin():
    for _ in range(10_000):
        pass


def test_the_frame_finishes_before_the_interrupt_is_raised():
    done = []
    with pytest.raises(KeyboardInterrupt):
        with held():
            os.kill(os.getpid(), signal.SIGINT)
            _spin()
            done.append(1)
    assert done == [1] and signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_process_that_ignores_ctrl_c_still_ignores_it_in_a_frame():
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with held():
            os.kill(os.getpid(), signal.SIGINT)
            _spin()
    finally:
        signal.signal(signal.SIGINT, before)


def test_a_sigterm_that_stops_a_run_is_held_too():
    from visreach.core.signals import Terminated, sigterm_as_interrupt

    done = []
    with sigterm_as_interrupt(), pytest.raises(Terminated):
        with held():
            os.kill(os.getpid(), signal.SIGTERM)
            _spin()
            done.append(1)
    assert done == [1]
