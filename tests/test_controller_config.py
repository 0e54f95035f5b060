"""The configuration packet (docs/protocol.md, CONFIGURE): the PC sends the controller's own
limits after every START_LINK when env.controller.configure is true; a value outside the
controller's compile-time maxima is refused with CONFIG_REFUSED and the setting's index, which
the PC reports by name; accepted limits are what the controller then clamps to. Against the
Python emulator and the compiled controller alike."""

import re
import shutil
from pathlib import Path

import pytest

from peg_torchrl.envs.config import TaskConfig
from peg_torchrl.robot import ControllerLink, ControllerRefused, LinkConfig
from peg_torchrl.robot.config import CONTROLLER_MAXIMA, ControllerLimits, controller_limits_problem
from peg_torchrl.robot.protocol import CONFIG_FIELDS, Mode, Status

LIMITS_H = Path(__file__).resolve().parents[1] / "controller" / "include" / "peg" / "limits.h"
EMULATOR_TASK = ("clearance_um=50", "task.geometry.hole_depth_mm=3", "task.episode.time_limit_s=2.5",
                 "watchdog_periods=100")
LOOSE = dict(realtime=False, watchdog_periods=100, reply_timeout_s=0.5)
BACKENDS = ["python", pytest.param("c", marks=pytest.mark.skipif(
    shutil.which("make") is None or shutil.which("cc") is None, reason="no C toolchain"))]


def test_the_python_maxima_are_the_c_headers():
    text = LIMITS_H.read_text()

    def define(name):
        return float(re.search(rf"#define {name} \(?(-?[0-9.]+)", text).group(1))

    assert CONTROLLER_MAXIMA["max_force_n"] == define("PEG_GP8_RATED_FORCE_N")
    assert CONTROLLER_MAXIMA["max_torque_nm"] == define("PEG_GP8_RATED_TORQUE_NM")
    assert CONTROLLER_MAXIMA["max_force_rate_n_per_s"] == define("PEG_MAX_FORCE_RATE_N_PER_S")
    assert CONTROLLER_MAXIMA["max_torque_rate_nm_per_s"] == define("PEG_MAX_TORQUE_RATE_NM_PER_S")
    assert CONTROLLER_MAXIMA["workspace_xy_mm"] == define("PEG_MAX_WORKSPACE_XY_MM")
    assert CONTROLLER_MAXIMA["workspace_z_min_mm"] == define("PEG_MIN_WORKSPACE_Z_MM")
    assert CONTROLLER_MAXIMA["workspace_z_max_mm"] == define("PEG_MAX_WORKSPACE_Z_MM")
    assert CONTROLLER_MAXIMA["max_tilt_deg"] == define("PEG_MAX_TILT_DEG")


def test_the_rule_names_the_first_bad_setting():
    good = ControllerLimits().values()
    assert controller_limits_problem(good) is None
    assert controller_limits_problem({**good, "max_force_n": 100.0})[0] == "max_force_n"
    assert controller_limits_problem({**good, "max_tilt_deg": float("nan")})[0] == "max_tilt_deg"
    assert controller_limits_problem({**good, "workspace_z_max_mm": -40.0})[0] == "workspace_z_max_mm"
    assert controller_limits_problem({**good, "workspace_z_min_mm": -31.0})[0] == "workspace_z_min_mm"


@pytest.mark.parametrize("backend", BACKENDS)
def test_configure_is_applied_or_refused_by_name(backend):
    from realtime_peers import counters, emulator_process

    with emulator_process(*EMULATOR_TASK, f"backend={backend}") as emu:
        with ControllerLink("127.0.0.1", emu.port, 0.01, LinkConfig(**LOOSE)) as link:
            link.start()
            st = link.configure({**ControllerLimits().values(), "max_force_n": 12.0})
            assert not st.status & Status.CONFIG_REFUSED
            link.exchange(Mode.RESET, start_pose=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
            st = link.exchange(Mode.RUN, (0.0, 0.0, -30.0, 0.0, 0.0, 0.0))
            assert st.applied_wrench[2] == -12.0 and st.status & Status.LIMIT_HIT  # the new limit
            for name, bad in (("max_force_n", 500.0), ("max_tilt_deg", 45.0), ("workspace_z_min_mm", -100.0)):
                with pytest.raises(ControllerRefused,
                                   match=rf"refused the configuration: {name}={bad!r} is outside"):
                    link.configure({**ControllerLimits().values(), name: bad})
            st = link.exchange(Mode.RUN, (0.0, 0.0, -30.0, 0.0, 0.0, 0.0))
            assert st.applied_wrench[2] == -12.0  # a refused CONFIGURE changed nothing
    assert counters(emu.stdout)["config_refused"] == 3


def test_env_controller_configure_sends_the_limits_at_every_link():
    from realtime_peers import counters, emulator_process

    from peg_torchrl.envs import ScriptedExpert
    from peg_torchrl.envs.hardware import make_hardware_env

    task = TaskConfig.from_overrides(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)
    with emulator_process(*EMULATOR_TASK) as emu:
        env = make_hardware_env(0, host="127.0.0.1", port=emu.port, task=task, link=LOOSE,
                                controller={"configure": True, "max_force_n": 9.0})
        try:
            # the PC pushes 10 N; the controller now clamps to 9 N: LIMIT_HIT, the PC stops
            td = env.rollout(300, ScriptedExpert(seed=0).as_module(), break_when_any_done=True)
            assert float(td["next", "physics_error"][-1]) == 1.0
            assert "LIMIT_HIT" in env.base_env.safety_stops[0]
        finally:
            env.close()
        env = make_hardware_env(0, host="127.0.0.1", port=emu.port, task=task, link=LOOSE,
                                controller={"configure": True, "max_force_n": 80.0})
        try:
            with pytest.raises(ControllerRefused, match="max_force_n=80.0 is outside its compile-time"):
                env.reset()
        finally:
            env.close()
    assert counters(emu.stdout)["configure"] == 2


def test_the_config_fields_are_the_specs():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "protocol.md").read_text()
    for name in CONFIG_FIELDS:
        assert f"`{name}`" in doc, name
