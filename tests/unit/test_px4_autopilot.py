"""flightctl.autopilots.px4: PX4's version from AUTOPILOT_VERSION and the output modes it accepts."""

from flightctl.autopilots.px4 import Px4Version, output_refusal


def _sw(major, minor, patch, kind):
    return major << 24 | minor << 16 | patch << 8 | kind


def test_version_decoding():
    assert str(Px4Version.from_sw_version(_sw(1, 17, 0, 64))) == "1.17.0 alpha"     # the SIH build here
    assert str(Px4Version.from_sw_version(_sw(1, 13, 3, 255))) == "1.13.3"         # the bundled imitation
    assert Px4Version.from_sw_version(_sw(1, 14, 0, 192)).kind == "rc"


def test_actuator_refused_from_1_14_on_with_one_line_naming_firmware_and_mode():
    for v in (_sw(1, 14, 0, 0), _sw(1, 15, 2, 255), _sw(1, 17, 0, 64), _sw(2, 0, 0, 255)):
        msg = output_refusal("actuator", Px4Version.from_sw_version(v))
        assert msg is not None and "\n" not in msg
        assert "PX4 " in msg and "--output actuator" in msg and "SET_ACTUATOR_CONTROL_TARGET" in msg


def test_actuator_accepted_up_to_1_13_and_unknown_version_refused():
    assert output_refusal("actuator", Px4Version.from_sw_version(_sw(1, 13, 3, 255))) is None
    assert output_refusal("actuator", Px4Version.from_sw_version(_sw(1, 12, 0, 255))) is None
    assert "did not report its version" in output_refusal("actuator", None)


def test_rates_and_attitude_accepted_by_every_version():
    for out in ("rates", "attitude"):
        assert output_refusal(out, None) is None
        assert output_refusal(out, Px4Version.from_sw_version(_sw(1, 17, 0, 64))) is None


def test_offboard_loss_note_warns_for_rtl_and_motor_stop():
    from flightctl.autopilots.px4 import offboard_loss_note

    assert "WARNING" in offboard_loss_note(0) and "RTL" in offboard_loss_note(0)   # real PX4's default
    assert "WARNING" not in offboard_loss_note(4)                                 # Land
    assert "motors stop" in offboard_loss_note(6)
    assert "unknown" in offboard_loss_note(None)


# ------------------------------------------------------------------------- the gains for PX4's rate loop
def test_rates_with_the_default_controller_fly_px4s_rate_loop_gains_and_set_wins():
    """PX4, rates output, the default params' controller: the core flies RATE_LOOP_GAINS (roll/pitch lambda 8,
    k 7, Phi 1.0 and the rest); a --set override of one of them wins; attitude output and ArduPilot do not take
    them; nor does a flight without PX4."""
    from flightctl.config import load_config
    from flightctl.session.samples import flight_config

    cfg = load_config()
    assert cfg.controller.axes.roll.k == 20.0                                    # the paper vehicle's
    px4 = flight_config(cfg, "rates", px4=True).controller
    assert (px4.axes.roll.lambda_per_s, px4.axes.roll.k, px4.axes.roll.boundary_layer) == (8.0, 7.0, 1.0)
    assert (px4.axes.north.lambda_per_s, px4.axes.north.k, px4.axes.east.boundary_layer) == (1.0, 1.5, 0.5)
    assert px4.max_tilt_deg == 14.0 and px4.disturbance_feedforward is False and px4.axes.yaw.k == 2.4
    assert px4.axes.altitude == cfg.controller.axes.altitude                    # not a rule of PX4's rate loop
    mine = load_config(overrides=["controller.axes.roll.k=20"])
    assert flight_config(mine, "rates", px4=True, explicit=["controller.axes.roll.k=20"]).controller.axes.roll.k == 20.0
    assert flight_config(cfg, "attitude", px4=True).controller == cfg.controller
    assert flight_config(cfg, "rates").controller == cfg.controller
    assert flight_config(cfg, "rates", ardupilot=True).controller.axes.roll == cfg.controller.axes.roll


def test_a_controller_file_of_the_flights_own_is_flown_as_it_is(tmp_path):
    """--params-file controller=FILE (here a copy of the bundled one): PX4's rate-loop gains do not replace it."""
    from pathlib import Path

    from flightctl.config import default_params_dir, load_config
    from flightctl.session.samples import flight_config

    f = tmp_path / "controller.yaml"
    f.write_text((Path(default_params_dir()) / "controller.yaml").read_text())
    cfg = load_config(files={"controller": f})
    assert flight_config(cfg, "rates", px4=True).controller == cfg.controller


def test_the_rate_loop_gains_carry_px4s_loops_where_the_paper_law_does_not():
    """The linear margins behind RATE_LOOP_GAINS (flightctl.control.loop_margin, docs/real-drone.md §11): the
    paper vehicle's roll law is unstable on PX4 SIH's identified rate loop and has under 3 ms of delay margin on
    the bundled SITL's model of PX4's loop; PX4's rate-loop gains have over 250 ms on both."""
    from flightctl.autopilots.px4 import RATE_LOOP_GAINS
    from flightctl.control.loop_margin import delay_margin_s, first_order_loop, max_pole_real, second_order_loop, smc_rate_law

    g = dict(o.split("=") for o in RATE_LOOP_GAINS)
    lam, k, phi = (float(g[f"controller.axes.roll.{n}"]) for n in ("lambda_per_s", "k", "boundary_layer"))
    real, model, hold = first_order_loop(0.056, 0.033, 1.10), second_order_loop(17.0, 0.65), 0.0025
    paper, ours = smc_rate_law(0.0785, 16.0, 20.0, 0.3), smc_rate_law(0.0785, lam, k, phi)
    assert max_pole_real(real, paper, hold) > 0.0 and delay_margin_s(model, paper, hold) < 0.003
    assert delay_margin_s(real, ours, hold) > 0.25 and delay_margin_s(model, ours, hold) > 0.25


def test_a_gain_changed_by_any_override_is_the_users():
    """A gain changed without being in the flight's --set list (a campaign's overrides reach the config so)
    still wins over PX4's rate-loop gains; the others are still replaced."""
    from flightctl.config import load_config
    from flightctl.session.samples import flight_config

    cfg = load_config(overrides=["controller.axes.north.lambda_per_s=1.3"])
    c = flight_config(cfg, "rates", px4=True).controller
    assert c.axes.north.lambda_per_s == 1.3 and c.axes.north.k == 1.5 and c.axes.roll.k == 7.0


def test_no_bundled_params_directory_is_no_default_controller(monkeypatch):
    """A broken or zipped install has no bundled params directory (bundled_params_dir raises ConfigError): the
    rule then looks only at the params directory in use, and the flight goes on (no exception at the core)."""
    from flightctl.config import ConfigError, load_config
    from flightctl.session import samples

    cfg = load_config()

    def broken():
        raise ConfigError("flightctl.params: not a directory on disk")

    monkeypatch.setattr(samples, "bundled_params_dir", broken)
    assert samples.flight_config(cfg, "rates", px4=True).controller.axes.roll.k == 7.0    # the checkout's params
    monkeypatch.setattr(samples, "default_params_dir", broken)
    assert samples.flight_config(cfg, "rates", px4=True).controller == cfg.controller
