"""Rig files: typed loading, one-line errors naming the key, --set overrides."""

from __future__ import annotations

import math

import pytest

from experiments.sweep import SweepParams
from plants import registry
from rig import config, logread, overrides
from rig.errors import ConfigError
from tests.conftest import HELICOPTER, ROOT, fresh_interpreter, run_cli, run_cli_json


def test_helicopter_rig_loads_with_seed_numbers() -> None:
    cfg, _ = config.load(HELICOPTER)
    assert cfg.rate_hz == 100.0
    assert cfg.channels["elevation"].settings.counts_per_rev == 2048
    assert cfg.limits["motor"].min == -6.0 and cfg.limits["motor"].max == 6.0
    assert cfg.plant.model == "helicopter_elevation_refined"
    r1 = cfg.plant.params.ranges[0]
    assert (r1.u_min, r1.a1, r1.a2, r1.b) == (0.1458, 0.061824, 0.2890, 0.1613)
    assert cfg.channels["motor"].settings.index == [0, 1]


def test_encoder_calibration_and_sign() -> None:
    cfg, _ = config.load(HELICOPTER, ["channels.elevation.sign=-1", "channels.elevation.counts_per_rev=4096"])
    ch = cfg.channels["elevation"].settings
    assert ch.counts_to_value(1024) == pytest.approx(-math.pi / 2)
    assert ch.value_to_counts(-math.pi / 2) == 1024


@pytest.mark.parametrize(
    ("assignment", "key", "fragment"),
    [
        ("channels.elevation.counts_per_rev=abc", "channels.elevation.counts_per_rev", "expected an integer"),
        ("channels.elevation.counts_per_rev=0", "channels.elevation.counts_per_rev", "must be > 0"),
        ("channels.elevation.sign=2", "channels.elevation.sign", "expected one of [-1, 1]"),
        ("channels.elevation.colour=1", "channels.elevation.colour", "unknown key"),
        ("channels.elevation.device=nope", "channels.elevation.device", "no device 'nope'"),
        ("limits.motor.max=-7", "limits.motor.max", "must exceed min"),
        # accepted and doing nothing, each: a rate bound on a command, a slew bound on a sensor
        ("limits.motor.rate_max=1.0", "limits.motor.rate_max", "'motor' is a command channel: rate_max trips on sensors"),
        ("limits.elevation.slew_max=1.0", "limits.elevation.slew_max", "'elevation' is a sensor channel: slew_max limits commands"),
        ("limits.motor.rate_window_ms=20", "limits.motor.rate_window_ms", "is the span rate_max is judged over: without a rate_max"),
        ("limits.elevation.rate_window_ms=-1", "limits.elevation.rate_window_ms", "must be >= 0.0"),
        # 100 V is 100 000 mV, more than CONFIGURE_OUTPUT's i16 carries: the codec raised a traceback at open
        ("channels.motor.safe=100.0", "channels.motor.safe", "is 100000 mV on the wire, outside the protocol's 16-bit range [-32768, 32767] mV"),
        ("plant.model=warp", "plant.model", "expected one of"),
        ("plant.bogus=1", "plant.bogus", "unknown key for any plant model"),
        ("plant.ranges[0]=1", "plant.ranges[0]", "unknown key"),
        ("plant.ranges=[]", "plant.ranges", "must not be empty"),
        ("devices.ioboard.watchdog_ms=5", "devices.ioboard.watchdog_ms", "must be >= 10"),
        ("devices.ioboard.transport=carrier-pigeon", "devices.ioboard.transport", "expected one of"),
        ("rate_hz=-1", "rate_hz", "must be >= 0.001"),
        # each raised from deep inside a run as a traceback (NumPy's generator, the session's timeout in ns)
        ("plant.seed=-1", "plant.seed", "must be >= 0, got -1"),
        ("devices.ioboard.timeout_ms=1e308", "devices.ioboard.timeout_ms", "must be <= 60000.0"),
        # untyped parts (another model's keys, an experiment's table before it is loaded): the log writer's JSON raised
        # "Object of type date is not JSON serializable", a traceback
        ("plant.num=1979-05-27", "plant.num", "1979-05-27 is a TOML date or time: no rig value is one"),
        # one slot twice: accepted, the channel drove it twice
        ("channels.motor.index=[0, 0]", "channels.motor.index", "lists 0 twice, got [0, 0]"),
        ("experiment.sweep.when=07:32:00", "experiment.sweep.when", "07:32:00 is a TOML date or time: no rig value is one"),
    ],
)
def test_bad_values_fail_with_one_line_naming_the_key(assignment: str, key: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as info:
        config.load(HELICOPTER, [assignment])
    message = str(info.value)
    assert "\n" not in message
    assert key in message
    assert fragment in message


def test_a_channel_name_that_two_devices_export_is_refused(tmp_path) -> None:
    """The gimbal's yaw encoder renamed ``imu.gyro_z``, the name the IMU exports too: the run completed with one
    ``imu.gyro_z_rad_s`` column reading 0.0 on every row, and the real gyro lost."""
    rig = tmp_path / "dup.toml"
    rig.write_text((ROOT / "rigs" / "gimbal-quad.toml").read_text().replace("[channels.yaw]", '[channels."imu.gyro_z"]', 1))
    with pytest.raises(ConfigError) as info:
        config.load(rig)
    assert str(info.value).endswith("channels.imu.gyro_z: channel 'imu.gyro_z' is exported by 'ioboard' and by 'imu': "
                                    "every channel needs a name of its own")


def test_linear_plant_overrides_from_the_issue() -> None:
    cfg, doc = config.load(
        HELICOPTER,
        ["plant.model=linear", "plant.num=[2.0]", "plant.den=[1,0.4,0.5]", "plant.delay_s=0.02"],
    )
    assert cfg.plant.model == "linear"
    assert cfg.plant.params.num == [2.0] and cfg.plant.params.den == [1.0, 0.4, 0.5]
    assert cfg.plant.delay_s == 0.02
    assert doc["plant"]["den"] == [1, 0.4, 0.5]


def test_improper_linear_plant_is_rejected_by_key() -> None:
    with pytest.raises(ConfigError, match=r"plant\.num: improper"):
        config.load(HELICOPTER, ["plant.model=linear", "plant.num=[1,2,3,4]"])


def test_override_values_parse_as_toml_or_bare_strings() -> None:
    assert overrides.parse_value("[1, 0.4]") == [1, 0.4]
    assert overrides.parse_value("true") is True
    assert overrides.parse_value("linear") == "linear"
    assert overrides.parse_value('"a b"') == "a b"
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        overrides.parse_assignment("no-equals-sign")
    with pytest.raises(ConfigError, match="rate_hz"):
        overrides.apply({"rate_hz": 100.0}, ["rate_hz.sub=1"])


def test_an_override_with_nothing_after_the_equals_sign_removes_the_key_so_its_default_applies(capsys, tmp_path) -> None:
    """``--set KEY=``: a rig file's optional key back to its default (the I/O board's 50-ms staleness limit to none, the
    default's 5 periods), an experiment's parameter back to its dataclass default; in order with the other ``--set``
    items; the empty TOML string is still a value."""
    quad = ROOT / "rigs" / "gimbal-quad.toml"
    assert config.load(quad)[0].devices["ioboard"].stale_ms == 50.0
    cfg, doc = config.load(quad, ["devices.ioboard.stale_ms="])
    assert cfg.devices["ioboard"].stale_ms is None and "stale_ms" not in doc["devices"]["ioboard"]
    assert config.load(quad, ["devices.ioboard.stale_ms=", "devices.ioboard.stale_ms=20"])[0].devices["ioboard"].stale_ms == 20.0
    assert config.load(quad, ["devices.ioboard.stale_ms=20", "devices.ioboard.stale_ms="])[0].devices["ioboard"].stale_ms is None
    assert overrides.parse_assignment('name=""') == (["name"], "")
    # an experiment's parameter, through rig run's experiment.KEY: the sweep's 3 periods → SweepParams' default 4; a
    # required one is refused by the schema, naming it
    run = ["run", "sweep", "--rig", HELICOPTER, "--backend", "lockstep", "--set", "experiment.freq_hz=[0.5]", "--set", "experiment.settle_s=1"]
    assert run_cli_json(capsys, *run, "--out", tmp_path / "s.mcap", "--set", "experiment.periods=")["stop_reason"] == "completed"
    params = logread.read(tmp_path / "s.mcap").metadata["experiment"]["params"]
    assert params["periods"] == SweepParams.__dataclass_fields__["periods"].default == 4 and "periods = 3" in HELICOPTER.read_text()
    code, _, err = run_cli(capsys, *run, "--out", tmp_path / "t.mcap", "--set", "experiment.amplitude=")
    assert code == 2 and err.strip().endswith("experiment.sweep.amplitude: missing required key")


@pytest.mark.parametrize("item", ["devices.ioboard.rate_hz=", "devices.ioboard.model.seed=", "rate_hz.sub="])
def test_removing_a_key_the_document_does_not_hold_is_refused_naming_it(item) -> None:
    """A misspelt or absent key would change nothing without a word."""
    with pytest.raises(ConfigError) as refused:
        config.load(ROOT / "rigs" / "gimbal-quad.toml", [item])
    assert (refused.value.key, refused.value.message) == (item[:-1], "is not in the rig document: nothing to remove (a key of the rig file that it leaves out has its default already)")


def test_bad_rig_file_on_the_command_line_prints_one_line(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(HELICOPTER.read_text().replace("counts_per_rev = 2048 ", 'counts_per_rev = "many" ', 1))
    code, out, err = run_cli(capsys, "run", "sweep", "--rig", bad, "--out", tmp_path / "x.mcap")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert "channels.elevation.counts_per_rev" in lines[0] and str(bad) in lines[0]


def test_toml_syntax_error_names_the_file(tmp_path) -> None:
    bad = tmp_path / "broken.toml"
    bad.write_text("name = \n")
    with pytest.raises(ConfigError, match="broken.toml"):
        config.load(bad)


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("experiment.output=elevator", "experiment.sweep.output: no sensor channel 'elevator' in this rig (has: elevation, pitch, travel)"),
        ("experiment.input=throttle", "experiment.sweep.input: no command channel 'throttle' in this rig (has: motor)"),
        ("experiment.periods=0", "experiment.sweep.periods: must be >= 1, got 0"),
        ("experiment.freq_hz=[0.1, -2]", "experiment.sweep.freq_hz: must be > 0.0, got -2"),
        ("experiment.wobble=1", "experiment.sweep.wobble: unknown key"),
    ],
)
def test_bad_experiment_parameters_fail_before_anything_runs(tmp_path, capsys, assignment: str, message: str) -> None:
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", out, "--set", assignment)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def _with_bus(extra: dict) -> dict:
    doc = config.read_document(HELICOPTER)
    doc["buses"] = {"usb0": {"transport": "serial", "port": "/dev/ttyACM0", "baud": 1000000}}
    doc["devices"]["ioboard"] = {k: v for k, v in doc["devices"]["ioboard"].items() if k not in ("transport", "port")} | extra
    return doc


def test_a_device_can_sit_on_a_named_bus_instead_of_its_own_port() -> None:
    cfg = config.from_document(_with_bus({"bus": "usb0"}))
    assert cfg.devices["ioboard"].bus == "usb0" and cfg.buses["usb0"].port == "/dev/ttyACM0"


@pytest.mark.parametrize(
    ("extra", "key", "fragment"),
    [
        ({"bus": "can9"}, "devices.ioboard.bus", "no bus 'can9' (buses: usb0)"),
        ({"bus": "usb0", "transport": "serial"}, "devices.ioboard.transport", "either transport (with port) or bus"),
        ({}, "devices.ioboard.transport", "either transport (with port) or bus"),
    ],
)
def test_bus_references_are_checked(extra: dict, key: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as info:
        config.from_document(_with_bus(extra))
    assert key in str(info.value) and fragment in str(info.value)


GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"


def test_a_rig_file_loads_only_its_own_plant_model() -> None:
    """Checking the gimbal's ``[plant]`` table imports the gimbal's module alone: the other models' modules (with
    their SciPy: 0.5–0.8 s here, before every run's first cycle and in the emulator process too) are imported only
    to tell a key of another model from an unknown one. A fresh interpreter loads the rig, then lists its modules."""
    others = {module for model, (module, _, _) in registry.MODELS.items() if model != "gimbal"}

    def modules(extra: str) -> set[str]:
        return fresh_interpreter(f"from rig import config\nconfig.load({str(GIMBAL_QUAD)!r}{extra})")[1]

    alone = modules("")
    assert "plants.gimbal" in alone and not alone & others and not any(m.split(".")[0] == "scipy" for m in alone)
    with_foreign_key = modules(", ['plant.den=[1.0, 2.0]']")  # the linear model's key: accepted, not validated
    assert others <= with_foreign_key


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_linear_plant_whose_leading_coefficient_is_too_small_to_divide_by_is_refused() -> None:
    """``den = [1e-320, 1]``: only an exact 0 was refused; the realization's division printed eight overflow warnings
    before failing further down."""
    with pytest.raises(ConfigError) as info:
        config.load(HELICOPTER, ["plant.model=linear", "plant.den=[1e-320, 1]"])
    assert str(info.value).endswith("plant.den: leading coefficient 9.99989e-321 is too small: the coefficients divided by "
                                    "it leave floating point")
    assert config.load(HELICOPTER, ["plant.model=linear", "plant.den=[1e-6, 1]"])[0].plant.params.den == [1e-6, 1.0]


def test_a_key_of_another_experiment_is_refused_naming_it(capsys, tmp_path) -> None:
    """``rig run hold --set experiment.sweep.amplitude=0.1`` had said "experiment.hold.sweep: unknown key": the
    key the user typed was not the one named. A sub-table of this experiment's that bears another one's name (the
    sweep's ``hold``) is still its own."""
    gimbal, out = ROOT / "rigs" / "gimbal-quad.toml", tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "hold", "--rig", gimbal, "--out", out, "--set", "experiment.sweep.amplitude=0.1")
    assert code == 2 and err.strip().splitlines() == [
        "rig run: error: experiment.sweep.amplitude: sets the sweep experiment's parameters, and this run is hold: "
        "its own are experiment.KEY or experiment.hold.KEY"]
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", out, "--set", "experiment.hold.bogus=1")
    assert code == 2 and err.startswith("rig run: error: experiment.sweep.hold.bogus: unknown key (known: attitude, ")
    assert not out.exists()


@pytest.mark.parametrize(("rig", "assignment", "message"), [
    ("gimbal-quad", "plant.bar.inertia_kgm2=[-0.0015, -0.0001, -0.0015]", "plant.bar.inertia_kgm2: must be >= 0.0, got -0.0015"),
    ("gimbal-quad", "plant.vehicle_inertia_kgm2=[0.0091, 0.0, 0.0176]", "plant.vehicle_inertia_kgm2: must be > 0.0, got 0.0"),
    ("gimbal-quad", "plant.gravity_m_s2=-9.81", "plant.gravity_m_s2: must be >= 0.0, got -9.81"),
    ("gimbal-quad", "plant.disturbances.gust.std_nm=[0.0, -0.02, 0.0]", "plant.disturbances.gust.std_nm: must be >= 0.0, got -0.02"),
    ("helicopter-3dof", "plant.coulomb_nm=[0.0, -1.0, 0.0]", "plant.coulomb_nm: must be >= 0.0, got -1.0"),
    ("helicopter-3dof", "plant.viscous_nms=[-0.05, 0.005, 0.05]", "plant.viscous_nms: must be >= 0.0, got -0.05"),
    ("quadrotor-sim", "plant.inertia_kgm2=[0.0, 1.0, 1.0]", "plant.inertia_kgm2: must be > 0.0, got 0.0"),
    ("birotor-sim", "plant.gravity_m_s2=-1.0", "plant.gravity_m_s2: must be >= 0.0, got -1.0"),
])
def test_a_physical_parameter_of_the_wrong_sign_is_refused_naming_it(rig, assignment, message) -> None:
    """A negative inertia, gravity, friction or noise std had loaded, and a gimbal hold on negative bar inertias
    completed with plausible metrics (a config fuzz audit)."""
    with pytest.raises(ConfigError) as refused:
        config.load(ROOT / "rigs" / f"{rig}.toml", [assignment])
    assert str(refused.value).endswith(message)


@pytest.mark.parametrize(("assignment", "shown"), [
    ('name=""', "''"), ('name="../helicopter"', "'../helicopter'"), ('name="a/b"', "'a/b'"), ('name=".hidden"', "'.hidden'"),
    ('name="a\\nb"', "'a\\nb'"), ("name=3", "3"),
])
def test_a_rig_name_that_cannot_name_its_latch_file_is_refused(assignment, shown) -> None:
    """The name names the rig's e-stop latch (``$RIG_STATE_DIR/estop/NAME.json``): an empty one had loaded (and
    ``rig estop --rig`` then refused the file), one with a '/' or '..' would have put the latch elsewhere."""
    with pytest.raises(ConfigError) as refused:
        config.load(HELICOPTER, [assignment])
    assert str(refused.value).endswith(f"name: expected the rig's name (letters, digits, '_', '.', '-'; it names its "
                                       f"e-stop latch), got {shown}")


def test_a_set_key_with_a_line_break_is_refused_on_one_line(capsys, tmp_path) -> None:
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", tmp_path / "x.mcap", "--set", "plant.de\nlay_s=1")
    assert code == 2 and err == "rig run: error: --set: 'plant.de\\nlay_s=1': expected --set KEY=VALUE with a dotted KEY\n"


@pytest.mark.parametrize(("assignment", "message"), [
    ("devices.imu.stale_ms=1e-9", "devices.imu.stale_ms: 1e-09 ms is not longer than one sample period (10 ms at 100 Hz): "
                                  "every sample would be stale"),
    ("devices.ioboard.stale_ms=2", "devices.ioboard.stale_ms: 2 ms is not longer than one sample period (2 ms at 500 Hz): "
                                   "every sample would be stale"),  # one sample per loop cycle
])
def test_a_staleness_limit_within_one_sample_period_is_refused(assignment, message) -> None:
    """It had loaded, and stopped every run ``device_stale`` (the IMU at once; the board on the bench)."""
    with pytest.raises(ConfigError) as refused:
        config.load(ROOT / "rigs" / "gimbal-quad.toml", [assignment])
    assert str(refused.value).endswith(message)


def test_an_experiment_table_that_nothing_reads_is_refused_naming_it(capsys, tmp_path) -> None:
    """A mistyped ``[experiment.swep]`` had loaded and been read by nothing, so the sweep ran on its defaults. The
    tables under ``experiment`` are the experiments' and the ones other commands read (``rig estimators``)."""
    bad = tmp_path / "typo.toml"
    bad.write_text(HELICOPTER.read_text(encoding="utf-8").replace("[experiment.sweep]", "[experiment.swep]", 1), encoding="utf-8")
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", bad, "--out", out)
    assert code == 2 and err == (f"rig run: error: {bad}: experiment.swep: no experiment and no table a command reads by "
                                 "that name (did you mean sweep?); experiments: delay, disturbance, hold, landing, "
                                 "staircase, sweep; read by rig estimators: estimators, imu\n")
    assert not out.exists()
    with pytest.raises(ConfigError) as refused:
        config.load(HELICOPTER, ["experiment.notes.text=1"])
    assert refused.value.key == "experiment.notes"
    assert refused.value.message.startswith("no experiment and no table a command reads by that name; experiments:")
    for rig in sorted((ROOT / "rigs").glob("*.toml")):  # every shipped rig's tables are ones something reads
        config.load(rig)


@pytest.mark.parametrize(("rig", "assignment", "message"), [
    ("gimbal-quad", "limits.motor1.min=1100.0", "limits.motor1: [1100, 2000] leaves out motor1's safe value 1000 us, "
                                            "which a stop writes unclamped"),
    ("helicopter", "limits.motor.max=-1.0", "limits.motor: [-6, -1] leaves out motor's safe value 0 V, "
                                          "which a stop writes unclamped"),
])
def test_a_command_limit_that_leaves_out_its_safe_value_is_refused(rig, assignment, message) -> None:
    """A limit above an ESC's stop pulse had loaded; a NaN (stop) command is written as the safe value unclamped, so the
    envelope and the stop disagreed on what the channel may be."""
    with pytest.raises(ConfigError) as refused:
        config.load(ROOT / "rigs" / f"{rig}.toml", [assignment])
    assert str(refused.value).endswith(message)
