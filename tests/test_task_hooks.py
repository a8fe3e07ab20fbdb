"""A task's scene (what the render and the replay draw) and its controller keywords are read from the task, when
they are needed: nothing outside the task module names its settings' attributes."""

from __future__ import annotations

import types

import numpy as np
import pytest

from agents.evaluate import cli as evaluate_cli
from agents.evaluate.suites import CONTROLLER_KEYWORDS, all_suites, controller_keywords
from quadcopter_env import registration
from quadcopter_env.engine.settings import EnvSettings
from quadcopter_env.tasks.scene import Scene


def test_the_hover_scene_is_the_flight_volume_around_the_target_and_the_ground():
    task = EnvSettings.from_kwargs(target_N=(1.0, 2.0, 3.0), flight_half_width_m=(1.0, 2.0, 0.8), ground_z_m=0.2).task
    scene = registration.task_scene(task)
    np.testing.assert_array_equal(scene.centre_N, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(scene.half_width_m, [1.0, 2.0, 0.8])
    assert scene.ground_z_m == 0.2 and scene.size_m == 2.0


def test_the_track_scene_holds_the_path_and_its_flight_volume_around_the_paths_centre():
    task = EnvSettings.from_kwargs(task="track", reference="circle", size_m=(1.5, 1.0), centre_N=(0.5, 0, 1.2)).task
    scene = registration.task_scene(task)
    np.testing.assert_array_equal(scene.centre_N, [0.5, 0.0, 1.2])
    np.testing.assert_array_equal(scene.half_width_m, np.array([1.5, 1.0, 0.0]) + task.max_position_error_m)


def test_a_task_without_a_scene_takes_the_default_tasks_and_one_whose_settings_cannot_is_told_to_define_it(
    monkeypatch,
):
    land = EnvSettings.from_kwargs(task="land").task  # the landing task declares no scene: hover's
    assert not hasattr(registration.TASKS["land"], "scene")
    np.testing.assert_array_equal(registration.task_scene(land).centre_N, land.target_N)

    class BareSettings:
        pass

    monkeypatch.setitem(registration.TASK_OF_SETTINGS, BareSettings, types.SimpleNamespace(NAME="bare"))
    with pytest.raises(TypeError, match=r"task 'bare' has no scene\(settings\).*'target_N'.*define scene"):
        registration.task_scene(BareSettings())


def test_a_scene_takes_a_scalar_half_width_for_every_axis():
    scene = Scene((0, 0, 1), 2.0, 0)
    np.testing.assert_array_equal(scene.half_width_m, [2.0, 2.0, 2.0])
    assert scene.centre_N.dtype == np.float64 and isinstance(scene.ground_z_m, float)


def test_controller_keywords_include_a_task_registered_after_the_evaluation_was_imported(monkeypatch):
    assert "late_keyword" not in controller_keywords()
    monkeypatch.setitem(registration.TASKS, "late", types.SimpleNamespace(CONTROLLER_KEYWORDS=("late_keyword",)))
    keywords = controller_keywords()
    assert keywords[: len(CONTROLLER_KEYWORDS)] == CONTROLLER_KEYWORDS and "late_keyword" in keywords
    assert "reference_lookahead" in keywords  # the tracking task's


def test_list_suites_prints_every_registered_suite_with_its_task_and_first_seed(capsys):
    assert evaluate_cli.main(["--list-suites"]) == {}
    out = capsys.readouterr().out
    for suite in all_suites().values():
        assert f"| {suite.name} | {suite.task} | {suite.seed} | {suite.criterion} |" in out
