"""edge.control.policy: when to record."""

from __future__ import annotations

import math

import pytest

from edge.control.policy import CapturePolicy, CapturePolicyConfig, PolicyInputs
from edge.core.errors import ConfigError

AUTO = CapturePolicyConfig(mode="auto", min_depth_m=2.0, max_depth_m=50.0, depth_hysteresis_m=0.5)


def test_command_mode_records_only_on_command() -> None:
    p = CapturePolicy()
    assert not p.step(PolicyInputs(armed=True, depth_m=10)).record
    d = p.step(PolicyInputs(armed=True, depth_m=10, commanded=True))
    assert d.record and d.reason == "commanded" and d.changed and d.projector_on
    assert not p.step(PolicyInputs(armed=True, depth_m=10, commanded=True)).changed


def test_auto_mode_depth_window_with_hysteresis() -> None:
    p = CapturePolicy(AUTO)
    assert not p.step(PolicyInputs(armed=True, depth_m=1.9)).record
    assert p.step(PolicyInputs(armed=True, depth_m=2.1)).record
    assert p.step(PolicyInputs(armed=True, depth_m=1.6)).record  # inside the hysteresis
    assert not p.step(PolicyInputs(armed=True, depth_m=1.4)).record
    assert not p.step(PolicyInputs(armed=False, depth_m=10)).record
    assert p.step(PolicyInputs(armed=True, depth_m=10)).record
    assert not p.step(PolicyInputs(armed=True, depth_m=60)).record
    # unknown depth keeps the last window state
    p.step(PolicyInputs(armed=True, depth_m=10))
    assert p.step(PolicyInputs(armed=True, depth_m=math.nan)).record


@pytest.mark.parametrize(
    ("inputs", "reason"),
    [
        (PolicyInputs(armed=True, depth_m=0.2, commanded=True), "surfaced"),
        (PolicyInputs(armed=True, depth_m=10, disk_free_mib=100, commanded=True), "low disk"),
        (PolicyInputs(armed=True, depth_m=10, cpu_temp_c=90, commanded=True), "over temperature"),
        (
            PolicyInputs(armed=True, depth_m=10, link_ok=False, commanded=True),
            "autopilot link lost",
        ),
    ],
)
def test_stop_conditions_override_and_cancel_commands(inputs: PolicyInputs, reason: str) -> None:
    d = CapturePolicy(AUTO).step(inputs)
    assert not d.record and d.reason == reason and d.cancel_command and d.severity <= 5


def test_stop_conditions_can_be_switched_off() -> None:
    cfg = CapturePolicyConfig(
        stop_on_surface=False,
        stop_on_low_disk=False,
        stop_on_over_temp=False,
        stop_on_link_lost=False,
    )
    d = CapturePolicy(cfg).step(
        PolicyInputs(depth_m=0.0, disk_free_mib=1, cpu_temp_c=99, link_ok=False, commanded=True)
    )
    assert d.record


def test_temperature_hysteresis() -> None:
    p = CapturePolicy(CapturePolicyConfig(max_cpu_temp_c=80, temp_hysteresis_c=5))
    assert not p.step(PolicyInputs(cpu_temp_c=81, commanded=True)).record
    assert not p.step(PolicyInputs(cpu_temp_c=77, commanded=True)).record
    assert p.step(PolicyInputs(cpu_temp_c=74, commanded=True)).record


def test_bad_config() -> None:
    with pytest.raises(ConfigError, match=r"mavlink\.capture\.mode"):
        CapturePolicyConfig(mode="always")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        CapturePolicyConfig(min_depth_m=5, max_depth_m=1)
