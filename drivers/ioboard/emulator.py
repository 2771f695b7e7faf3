"""Device emulator of the I/O board (protocol v2): the board's side of the codec, backed by the simulated plant.

It answers exactly as the firmware must (PROTOCOL.md): INFO (then back to the
power-up state), ACK for CONFIGURE and CONFIGURE_OUTPUT (busy while enabled,
refusing what ``Info.check_output`` refuses, else the new safe value at once),
SAMPLE with the encoder counts of the plant's outputs (wrapping like 32-bit
counters), and COMMAND applied per output in its configured unit, clamped to
its range; ENABLE clear, outputs not named, and the command watchdog all drive
outputs to their configured safe values. Each board output drives the plant
input of its channel's name, converted back to the channel's unit (V, µs,
rad): ``PlantPort``, shared with the C firmware's emulator
(``drivers.ioboard.firmware_sim``). Time comes from the clock it is given
(virtual in lockstep, wall in emulated mode), so the same object serves both
backends; the watchdog expiry is its one self-timed event (``next_event_s``).
With ``reset_s`` the board restarts when its port comes back (``replugged``, an
unplug fault's end; an Arduino Mega resets on the DTR of the host's open): its
bootloader swallows what comes for ``reset_s``, then it runs from power-up, its
clock and encoder counts from 0. ``from_rig`` serves this emulator or the firmware, as the device's
``emulator`` setting says.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from drivers.ioboard import codec
from drivers.ioboard.channels import IOBoardChannel, board_channels, wrap_i32
from drivers.sim_world import SimWorld, counted
from rig.errors import ConfigError

N_ENCODERS = 3
N_OUTPUTS = 8
ANALOG_RANGE_MV = (-6000, 6000)  # the helicopter amplifiers' ±6 V (seed 003 ch. 4)
PWM_FRAME_HZ = 400  # ESC-style frame; a 2000-µs pulse fits (PROTOCOL.md)
POWER_UP_WATCHDOG_MS = 100
CLOCK_RESOLUTION_S = 1e-9  # event times travel as integer ns: an expiry "at" due may read 1 ns early


@dataclass(frozen=True)
class BoardBinding:
    """Which plant signal each board slot carries: ``encoders[i]`` / ``outputs[j]`` = (plant index, channel) or None."""

    encoders: tuple[tuple[int, IOBoardChannel] | None, ...]
    outputs: tuple[tuple[int, IOBoardChannel] | None, ...]


def board_info() -> codec.Info:
    """What the emulated board reports: 3 counters, 8 outputs each analog (±6 V) or PWM (400 Hz)."""
    out = codec.OutputInfo(analog=True, pwm=True, analog_min_mv=ANALOG_RANGE_MV[0], analog_max_mv=ANALOG_RANGE_MV[1], pwm_frame_hz=PWM_FRAME_HZ)
    return codec.Info(n_encoders=N_ENCODERS, outputs=(out,) * N_OUTPUTS)


class PlantPort:
    """The plant side of a board: its encoder slots read plant outputs, its outputs drive plant inputs (``BoardBinding``)."""

    def __init__(self, world: SimWorld, binding: BoardBinding) -> None:
        self._world = world
        self._binding = binding
        # per plant input, in order of first appearance, the (output slot, channel) pairs that drive it: drive()'s
        # grouping, done once per binding instead of once per COMMAND
        inputs: dict[int, list[tuple[int, IOBoardChannel]]] = {}
        for slot, target in enumerate(binding.outputs):
            if target is not None:
                inputs.setdefault(target[0], []).append((slot, target[1]))
        self._inputs = [(index, tuple(slots)) for index, slots in inputs.items()]

    def _encoder_counts(self, y: list[float]) -> list[int]:
        """Each encoder slot's counts of plant outputs ``y`` (0 for a slot no plant output is bound to)."""
        return [0 if source is None else source[1].value_to_counts(y[source[0]]) for source in self._binding.encoders]

    def counts(self, t: float) -> list[int]:
        """What each encoder slot counts at time ``t`` [s] (0 for a slot no plant output is bound to)."""
        return counted(self._world, t, self._encoder_counts)

    def drive(self, raw: list[int], t: float) -> None:
        """The board's outputs are ``raw`` [mV or µs] from time ``t`` [s] on; outputs sharing a plant input average."""
        self._world.advance_to(t)
        n = len(raw)
        values = {}
        for index, slots in self._inputs:
            driven = [channel.from_raw(raw[slot]) for slot, channel in slots if slot < n]
            if driven:
                values[index] = sum(driven) / len(driven)
        self._world.set_inputs(values, t)


class IOBoardEmulator:
    """The board: ``feed(host bytes) -> reply bytes``; the watchdog expiry is ``next_event_s``/``emit``."""

    def __init__(self, world: SimWorld, binding: BoardBinding, clock_s: Callable[[], float], clock_ppm: float = 0.0,
                 reset_s: float = 0.0) -> None:
        self._port = PlantPort(world, binding)
        self._reset_s = reset_s
        self._booted_s = 0.0  # when its application last started: its clock's zero, and the end of a bootloader
        self._count_zero: list[int] | None = None  # what the encoders read when it last restarted (its counts start at 0)
        self._clock_rate = 1.0 + clock_ppm * 1e-6  # its µs counter runs this much fast (a crystal error)
        self.stamp_offset_s = 0.0  # added to its timestamps only (a clock jump; drivers.faulty)
        self._clock_s = clock_s
        self._decoder = codec.FrameDecoder(codec.HOST_MESSAGES)
        self.info = board_info()
        self._last_command_s: float | None = None
        self._last_command_seq = 0
        self.outputs_raw: list[int] = [0] * N_OUTPUTS
        self._power_up(0.0)

    def _power_up(self, now: float) -> None:
        """The state at power-up and after HELLO: outputs unconfigured (driving 0), disabled, watchdog 100 ms, status clear."""
        self.watchdog_s = POWER_UP_WATCHDOG_MS / 1000.0
        self.output_configs: list[codec.ConfigureOutput | None] = [None] * N_OUTPUTS
        self.enabled = False
        self.status = 0
        if any(self.outputs_raw):
            self._apply([0] * N_OUTPUTS, now)

    @property
    def rx_errors(self) -> int:
        """Frames the board dropped (CRC, length, type, payload)."""
        return self._decoder.stats.errors

    def replugged(self) -> None:
        """The board's port came back: with ``reset_s``, it restarts (see module docstring)."""
        if self._reset_s:
            now = self._clock_s()
            self._power_up(now)
            self._last_command_seq = 0  # its RAM is new: no COMMAND applied yet
            self._booted_s = now + self._reset_s
            self._count_zero = self._port.counts(now)
            self._decoder = codec.FrameDecoder(codec.HOST_MESSAGES)

    def feed(self, data: bytes) -> bytes:
        """Handle host bytes received now; return the board's answers (none while its bootloader runs)."""
        now = self._clock_s()
        if now < self._booted_s:
            return b""
        self._expire(now)
        decoder = self._decoder
        decoder.receive_data(data)
        out = b""
        while (event := decoder.next_event()) is not None:
            if isinstance(event, codec.FrameError):
                continue
            reply = self._handle(event, now)
            if reply is not None:
                out += codec.encode(reply, event.seq)
        return out

    def next_event_s(self) -> float | None:
        """When the watchdog expires, if outputs are enabled."""
        if self.enabled and self._last_command_s is not None:
            return self._last_command_s + self.watchdog_s
        return None

    def emit(self) -> bytes:
        """Run the watchdog (it sends nothing)."""
        self._expire(self._clock_s())
        return b""

    def _expire(self, now: float) -> None:
        due = self.next_event_s()
        if due is not None and now >= due - CLOCK_RESOLUTION_S:
            self._apply(self._safe_values(), due)
            self.enabled = False
            self.status = (self.status | codec.STATUS_WATCHDOG) & ~codec.STATUS_ENABLED

    def _handle(self, message: codec.Message, now: float) -> codec.Message | None:
        if isinstance(message, codec.RequestSample):
            return self._sample(now)
        if isinstance(message, codec.Command):
            self._command(message, now)
            return None
        if isinstance(message, codec.Configure):
            if not 10 <= message.watchdog_ms <= 60000:
                return codec.Ack(acked_type=codec.Configure.TYPE, code=codec.ACK_BAD_VALUE)
            self.watchdog_s = message.watchdog_ms / 1000.0
            return codec.Ack(acked_type=codec.Configure.TYPE, code=codec.ACK_OK)
        if isinstance(message, codec.ConfigureOutput):
            return codec.Ack(acked_type=codec.ConfigureOutput.TYPE, code=self._configure_output(message, now))
        if isinstance(message, codec.Hello):
            self._power_up(now)
            return self.info
        return None

    def _configure_output(self, message: codec.ConfigureOutput, now: float) -> int:
        """ACK code of CONFIGURE_OUTPUT: busy while enabled, bad value as ``check_output``; else its safe value at once."""
        if self.enabled:
            return codec.ACK_BUSY
        if self.info.check_output(message) is not None:
            return codec.ACK_BAD_VALUE
        self.output_configs[message.index] = message
        raw = list(self.outputs_raw)
        raw[message.index] = message.safe
        self._apply(raw, now)
        return codec.ACK_OK

    def _safe_values(self) -> list[int]:
        return [c.safe if c is not None else 0 for c in self.output_configs]

    def _command(self, message: codec.Command, now: float) -> None:
        values = self._safe_values()
        clamped = False
        if message.enable:
            for i, value in enumerate(message.values):
                c = self.output_configs[i] if i < N_OUTPUTS else None
                if c is None:  # no such output, or not configured: ignored; reported unless 0 for an existing one (its line's)
                    clamped |= i >= N_OUTPUTS or value != 0
                    continue
                values[i] = min(c.maximum, max(c.minimum, value))
                clamped |= values[i] != value
        self.status &= ~(codec.STATUS_WATCHDOG | codec.STATUS_OUTPUT_CLAMPED | codec.STATUS_ENABLED)
        if clamped:
            self.status |= codec.STATUS_OUTPUT_CLAMPED
        self.enabled = message.enable
        if self.enabled:
            self.status |= codec.STATUS_ENABLED
        self._apply(values, now)
        self._last_command_s = now
        self._last_command_seq = message.seq

    def _apply(self, raw: list[int], t: float) -> None:
        self.outputs_raw = raw
        self._port.drive(raw, t)

    def _counts(self, now: float) -> list[int]:
        """The encoder counters now: the plant's, less what they read when the board last restarted (if it did)."""
        counts = self._port.counts(now)
        zero = self._count_zero
        return counts if zero is None else [wrap_i32(c - z) for c, z in zip(counts, zero)]

    def _sample(self, now: float) -> codec.Sample:
        # unchecked: every field fits by construction (masked to u32 / u16, counts wrapped to i32, status bits of a
        # u8, the seq of a decoded COMMAND)
        return codec.Sample.unchecked(
            t_us=int(((now - self._booted_s) * self._clock_rate + self.stamp_offset_s) * 1e6) & 0xFFFFFFFF,
            counts=tuple(self._counts(now)),
            status=self.status,
            last_command_seq=self._last_command_seq,
            rx_errors=self.rx_errors & 0xFFFF,
            seq=0,
        )


def binding(rig: Any, device_name: str, world: SimWorld) -> BoardBinding:
    """Bind board slots to plant signals by channel name (an encoder reads the output, an output drives the input).

    Channels with no plant signal of their name read 0 / drive nothing; an
    output whose plant input has another unit is a ``ConfigError``.
    """
    plant = world.plant
    outputs = {s.name: i for i, s in enumerate(plant.outputs)}
    inputs = {s.name: (i, s.unit) for i, s in enumerate(plant.inputs)}
    encoders: list[tuple[int, IOBoardChannel] | None] = [None] * N_ENCODERS
    board_outputs: list[tuple[int, IOBoardChannel] | None] = [None] * N_OUTPUTS
    for name, channel in board_channels(rig, device_name).items():
        if channel.kind == "encoder":
            if name in outputs and channel.index[0] < N_ENCODERS:
                encoders[channel.index[0]] = (outputs[name], channel)
        elif name in inputs:
            index, unit = inputs[name]
            if unit != channel.unit_name:
                raise ConfigError(f"channels.{name}.kind", f"drives plant input {name!r} in {unit!r}, but a {channel.kind} channel is in {channel.unit_name!r}")
            for slot in channel.index:
                if slot < N_OUTPUTS:
                    board_outputs[slot] = (index, channel)
    return BoardBinding(encoders=tuple(encoders), outputs=tuple(board_outputs))


def from_rig(rig: Any, device_name: str, world: SimWorld, clock_s: Callable[[], float]) -> Any:
    """The emulator of device ``device_name`` of ``rig``, bound to ``world`` by channel names.

    ``[devices.NAME] emulator`` picks it: ``python`` (this module) or ``firmware`` (the C board application
    on its simulated hardware, ``firmware/build/libioboard-sim.so``; ``drivers.ioboard.firmware_sim``).
    """
    board = binding(rig, device_name, world)
    settings = rig.devices[device_name].settings
    if settings.emulator == "firmware":
        if settings.emulated_reset_ms:
            raise ConfigError(f"devices.{device_name}.emulated_reset_ms", "the firmware emulator does not restart on a replug "
                                                                         "(emulator = \"python\" models it)")
        if settings.emulated_clock_ppm:
            raise ConfigError(f"devices.{device_name}.emulated_clock_ppm", "the firmware emulator's clock has no crystal error "
                                                                          "(emulator = \"python\" models it)")
        from drivers.ioboard.firmware_sim import FirmwareBoardEmulator

        return FirmwareBoardEmulator(PlantPort(world, board), clock_s)
    return IOBoardEmulator(world, board, clock_s, settings.emulated_clock_ppm, settings.emulated_reset_ms / 1000.0)
