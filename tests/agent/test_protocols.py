"""The contracts as types: the built-ins are what the protocols say, the hooks are looked up in one place, the
run statuses are an enumeration whose values are the strings the JSON always had."""

import json
import typing

import pytest

from dobdrive.agent.controllers import contract
from dobdrive.agent.controllers.registry import BUILTINS
from dobdrive.agent.engine import STATUSES, Case, NoHost
from dobdrive.agent.protocols import Controller, Host, Plant, Sink
from dobdrive.agent.status import DIVERGED, FAILED, RunStatus
from dobdrive.scenarios import load_scenario, run_case
from dobdrive.scenarios.api import BuiltCase, build_case


def _members(protocol) -> set[str]:
    return {name for name in protocol.__dict__ if not name.startswith("_")} | set(protocol.__annotations__)


@pytest.mark.parametrize("name", sorted(BUILTINS))
def test_every_builtin_controller_is_a_controller(name):
    built = build_case(load_scenario("paper-ellipse").with_overrides(duration_s=0.1), name)
    assert isinstance(built, BuiltCase)
    assert isinstance(built.case.controller, Controller), name
    assert isinstance(built.case.plant, Plant) and isinstance(built.case.host, Host)


@pytest.mark.parametrize("plant", ["linear", "nonlinear"])
def test_both_shipped_plants_and_the_host_without_a_world_meet_the_protocols(plant):
    case = build_case(load_scenario("paper-ellipse").with_overrides(duration_s=0.1, plant=plant), "pd").case
    assert isinstance(case.plant, Plant) and isinstance(case.host, NoHost) and isinstance(case.host, Host)


def test_the_sumo_host_and_the_live_sink_have_every_member_of_their_protocols():
    from dobdrive.agent.sumo_host import SumoHost
    from dobdrive.scenarios.output.recording import _LiveSink

    for klass, protocol in ((SumoHost, Host), (_LiveSink, Sink)):
        missing = {m for m in _members(protocol) if not hasattr(klass, m) and m not in klass.__init__.__code__.co_names}
        assert not missing, (klass.__name__, missing)


def test_an_object_missing_step_is_not_a_controller():
    class NoStep:
        def reset(self):
            pass

    assert not isinstance(NoStep(), Controller)


def test_the_case_is_typed_with_the_protocols():
    hints = typing.get_type_hints(Case)
    assert hints["controller"] is Controller and hints["plant"] is Plant and hints["host"] is Host
    assert hints["sink"] == Sink | None
    assert not [name for name, hint in hints.items() if hint is object], hints


def test_the_hooks_are_documented_once_and_looked_up_in_one_place():
    assert set(contract.HOOKS) == {f.name for f in contract.Hooks.__dataclass_fields__.values()}
    for hook in contract.HOOKS:
        assert f"``{hook}" in contract.__doc__, hook

    class WithHooks:
        estimate = 0.0

        def reset(self):
            pass

        def step(self, m):
            return 0.0

        def schedule_speed(self, speed_mps):
            pass

    hooks = contract.hooks_of(WithHooks())
    assert hooks.estimate and not hooks.delay_estimate_s and hooks.schedule_speed is not None
    assert hooks.warm_start is None and hooks.step_deviation is None


def test_run_statuses_are_an_enumeration_with_the_json_values_unchanged():
    # the strings summaries, JSON files and sweep tables have always carried (README, "Sweeps")
    assert STATUSES == ("ok", "unstable", "left the road", "interrupted", "controller error")
    assert RunStatus.ERROR == "error" and RunStatus.ERROR.value not in STATUSES
    assert DIVERGED == {"unstable", "left the road"} and FAILED == DIVERGED | {"controller error"}
    result = run_case(load_scenario("paper-ellipse").with_overrides(duration_s=0.5), "pd")
    status = result.summary["status"]
    assert status is RunStatus.OK and json.loads(json.dumps({"status": status})) == {"status": "ok"}
