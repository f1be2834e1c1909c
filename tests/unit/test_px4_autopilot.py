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
