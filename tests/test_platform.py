"""platform=car | small_robot: one place for the platform's scale, feeding the readers, GPL and replay."""
import pytest

from synbench.config import compose

# (key, car value = the numbers before presets existed, small_robot value)
KEYS = [("data.camera.height_m", 1.4, 0.1), ("data.camera.pitch_rad", 0.0524, 0.2618),
        ("data.vehicle.wheelbase_m", 2.78, 0.139), ("data.ncp_h5.speed_mps", 10.0, 0.5),
        ("augment.gpl.lateral_max_m", 1.8, 0.09), ("augment.gpl.yaw_max_rad", 0.25, 0.25),
        ("augment.gpl.omega", 0.8, 0.8)]


def get(cfg, dotted):
    for k in dotted.split("."):
        cfg = cfg[k]
    return cfg


@pytest.mark.parametrize("preset, col", [("car", 1), ("small_robot", 2)])
def test_presets_feed_every_scale_key(preset, col):
    cfg = compose([f"platform={preset}"])
    assert str(cfg.platform.name) == preset
    for row in KEYS:
        assert get(cfg, row[0]) == pytest.approx(row[col]), row[0]
    width = {"car": 4.0, "small_robot": 0.2}[preset]
    assert compose([f"platform={preset}", "sim=replay"]).sim.road_width == width
    vista = compose([f"platform={preset}", "sim=vista"]).sim
    assert vista.road_width == width and vista.wheel_base == get(cfg, "data.vehicle.wheelbase_m")


def test_car_is_the_default_and_one_key_can_be_overridden():
    assert str(compose([]).platform.name) == "car"
    cfg = compose(["platform.lane_width_m=3.0", "sim=replay"])
    assert cfg.sim.road_width == 3.0
    assert compose(["augment.gpl.omega=0.5"]).augment.gpl.omega == 0.5     # a derived key stays overridable


def test_small_robot_recovery_commands_scale_with_the_platform():
    """Lengths x 0.05 and speed x 0.05: the recovery command's largest curvature is the car's x 20."""
    from synbench.data.gpl import MIN_SPEED
    from synbench.roadsim.expert import expert_command

    def peak(p):
        c = compose([f"platform={p}"])
        g = c.augment.gpl
        v = max(float(c.platform.speed_mps), MIN_SPEED)      # the recovery controller's speed floor
        return abs(float(expert_command(0.0, float(g.lateral_max_m), float(g.yaw_max_rad), v,
                                        float(g.omega), float(g.zeta))))
    assert peak("small_robot") == pytest.approx(20 * peak("car"))
