"""The end effector's infrared thermometer: an MLX90614 on the I2C bus, in the firmware and in the emulator.

The firmware (firmware/flowgraph_fw/mlx90614.cpp) reads the object temperature (RAM 0x07) every 50 ms with
an SMBus "read word" (START, addr+W, command, repeated START, addr+R, LSB, MSB, PEC, STOP) from the TWI
interrupt, checks the PEC and the error flag, and reports the last good value; a failed read sets report
flag 32. The emulator (firmware/sim/fgsim.c) puts an MLX90614 on simavr's TWI; ``thermo`` sets its
registers, ``thermo-fault`` breaks it.  The PEC reference here runs without the emulator; the rest goes
through the host's link to the real firmware in simavr, as tests/test_serial_sim.py does, and is skipped
with the reason when the toolchain or simavr is missing.
"""
from __future__ import annotations

import time

import pytest

from flowgraph_firmware.sim.fgsim import THERMOMETER_FAULTS, mlx90614_celsius, smbus_pec
from polling import wait_until

FLAG_MOVING = 1
FLAG_THERMO = 32          # PROTOCOL.md: thermometer fault
DEADLINE = 20.0           # generous: a loaded machine may run the emulator behind real time



# ---- the PEC reference -----------------------------------------------------------------------------
def test_pec_reference_gives_the_data_sheets_read_word_example():
    """The MLX90614 data sheet's read word example (its "SMBus read word" figure, as the drivers that cite
    it quote it): Tobj1 (command 0x07) read at address 0x5A returns 0x3AD2 with the PEC 0x30.  Recomputed
    here over addr+W, command, addr+R, LSB, MSB: 0x30."""
    frame = bytes([0x5A << 1, 0x07, 0x5A << 1 | 1, 0xD2, 0x3A])
    assert frame.hex() == "b407b5d23a"
    assert smbus_pec(frame) == 0x30
    assert round(mlx90614_celsius(0x3AD2), 2) == 28.01     # 15058 * 0.02 K = 301.16 K


def test_pec_reference_gives_the_application_notes_write_example():
    """Melexis's application note "SMBus communication with MLX90614" (rev 004), erasing EEPROM 0x0E: address
    0x00 (every MLX90614 answers it), command 0x2E, data 0x0000, PEC 0x6F (its pseudo code, as quoted on
    edaboard.com/posts/1129280).  Recomputed: 0x6F."""
    assert smbus_pec(bytes([0x00, 0x2E, 0x00, 0x00])) == 0x6F


def test_pec_is_crc8_smbus_and_sees_every_single_bit_flip():
    assert smbus_pec(b"123456789") == 0xF4                  # the catalogue's check value of CRC-8/SMBUS
    frame = bytes([0xB4, 0x07, 0xB5, 0xD2, 0x3A, 0x30])     # with its PEC, the CRC of the whole is 0
    assert smbus_pec(frame) == 0
    for bit in range(len(frame) * 8):
        bad = bytearray(frame)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert smbus_pec(bytes(bad)) != 0, bit


def test_error_flag_and_temperature_words():
    assert mlx90614_celsius(0x27AD) == pytest.approx(-70.01)   # the data sheet's Tobj1 sweep, -70.01 ...
    assert mlx90614_celsius(0x7FFF) == pytest.approx(382.19)   # ... to +382.19 degC
    assert mlx90614_celsius(0x8000 | 0x3AD2) == mlx90614_celsius(0x3AD2)   # bit 15 is a flag, not a value


# ---- through the host's link to the emulated board -------------------------------------------------
def _unavailable() -> str | None:
    try:
        import serial  # noqa: F401
    except ImportError:
        return "pyserial is not installed"
    from flowgraph_nodes.live import backends
    return backends.missing("sim")


class Reports:
    """Every report the link receives, and waiting for one."""

    def __init__(self, link):
        self.items: list = []
        link.add_listener(lambda msg: self.items.append(msg) if type(msg).__name__ == "Report" else None)

    def wait(self, pred, what, timeout=DEADLINE):
        """The first report arriving from now on for which pred holds."""
        start = len(self.items)
        return wait_until(lambda: next((r for r in self.items[start:] if pred(r)), None), timeout, what)

    def more(self, n, what="more reports"):
        """Wait for n more reports; return them."""
        start = len(self.items)
        wait_until(lambda: len(self.items) >= start + n, DEADLINE, what)
        return self.items[start:start + n]


def _open_link(stop_feeder: bool):
    why = _unavailable()
    if why:
        pytest.skip(f"emulated board unavailable: {why}")
    from flowgraph_nodes.live import backends
    lk = backends.open_link("sim")
    if not lk.wait_connected(DEADLINE):
        lk.close()
        pytest.fail("the emulated board did not connect")
    if stop_feeder:
        lk.board.feeder.stop()           # the test plays the thermometer itself
    return lk


@pytest.fixture
def link():
    lk = _open_link(stop_feeder=True)
    try:
        yield lk
    finally:
        lk.close()


@pytest.fixture
def reports(link):
    r = Reports(link)
    link.subscribe(20)
    return r


def near(centi: int, celsius: float) -> bool:
    """Within the part's resolution: it holds the nearest 0.02 K, so within 0.01 degC (one centi-degC)."""
    return abs(centi - round(celsius * 100)) <= 1


@pytest.mark.parametrize("obj, amb", [(31.5, 22.0), (-12.34, 40.0), (150.07, 25.0), (28.01, 28.01)])
@pytest.mark.slow
@pytest.mark.emulator
def test_the_object_temperature_set_on_the_part_reaches_the_report(link, reports, obj, amb):
    link.board.set_thermometer(obj, amb)
    held = link.board.thermometer()
    assert held.object_c == pytest.approx(obj, abs=0.0101) and held.ambient_c == pytest.approx(amb, abs=0.0101)
    r = reports.wait(lambda r: near(r.temperature_centi, obj) and not r.flags & FLAG_THERMO,
                     f"a report of {obj} degC")
    assert r.temperature_centi == round(held.object_c * 100)   # exactly the part's word: 2 * raw - 27315


@pytest.mark.slow
@pytest.mark.emulator
def test_object_and_ambient_are_distinct_registers(link, reports):
    """The report carries the object temperature (RAM 0x07), never the ambient one (RAM 0x06)."""
    for obj, amb in [(30.0, 20.0), (20.0, 30.0)]:
        link.board.set_thermometer(obj, amb)
        reports.wait(lambda r: near(r.temperature_centi, obj), f"the object at {obj} degC")
        assert all(near(r.temperature_centi, obj) for r in reports.more(5))   # not the ambient, not mixed
        t = link.board.thermometer()
        assert (t.object_c, t.ambient_c) == (pytest.approx(obj, abs=0.011), pytest.approx(amb, abs=0.011))
        assert link.board.thermometer_frame()[1] == 0x07       # the command the firmware sent: Tobj1


@pytest.mark.slow
@pytest.mark.emulator
def test_the_firmware_reads_the_data_sheets_read_word_at_100_khz(link, reports):
    """The bytes on the emulated bus are the data sheet's example, and a read takes its bus time at 100 kHz."""
    link.board.set_thermometer(28.01, 21.0)
    reports.wait(lambda r: r.temperature_centi == 2801 and not r.flags & FLAG_THERMO, "28.01 degC")
    frame = link.board.thermometer_frame()
    assert frame == bytes.fromhex("B4 07 B5 D2 3A 30")          # addr+W, Tobj1, addr+R, 0x3AD2, PEC
    assert smbus_pec(frame[:5]) == frame[5]
    # START, 3 bytes, repeated START, 3 bytes at 10 us per SCL period: 560 us, and the ISRs in between
    assert 540 <= link.board.thermometer().last_read_us <= 800


@pytest.mark.parametrize("fault", [f for f in THERMOMETER_FAULTS if f != "off"])
@pytest.mark.slow
@pytest.mark.emulator
def test_a_failed_read_sets_the_fault_flag_and_keeps_the_last_good_value(link, reports, fault):
    """pec: the answer is corrupt (PEC mismatch); nack: no part answers; error: the part's error flag;
    hang: the bus is held and the read times out. The report keeps the last good temperature, with flag 32,
    until a read succeeds again."""
    board = link.board
    board.set_thermometer(31.5, 22.0)
    good = reports.wait(lambda r: near(r.temperature_centi, 31.5) and not r.flags & FLAG_THERMO, "a good reading")
    n = len(reports.items)
    board.set_thermometer_fault(fault)
    reads = board.thermometer().reads
    board.set_thermometer(45.0, 22.0)                 # what a reader taking the faulty answers would show
    reports.wait(lambda r: r.flags & FLAG_THERMO, "the thermometer fault flag")
    later = reports.more(10)                          # 200 ms, four reads or so: all of them fail
    assert all(r.flags & FLAG_THERMO for r in later)
    assert all(r.temperature_centi == good.temperature_centi for r in reports.items[n:])   # the last good value
    answered = board.thermometer().reads - reads
    if fault in ("nack", "hang"):
        assert answered == 0                          # no read word completes
    else:
        assert answered >= 3                          # they complete, and the firmware refuses them
    board.set_thermometer_fault("off")
    r = reports.wait(lambda r: not r.flags & FLAG_THERMO, "the fault flag cleared")
    assert near(r.temperature_centi, 45.0)            # the first good read after the fault
    assert link.health().healthy


@pytest.mark.parametrize("fault", ["off", "hang"])
@pytest.mark.slow
@pytest.mark.emulator
def test_motion_runs_while_the_thermometer_is_polled(link, reports, fault):
    """The read runs from the TWI interrupt and a hung bus times out from the main loop: the axes reach
    their targets to the step, the board answers at once, and (no fault) the reads go on during the move."""
    board = link.board
    board.set_thermometer(33.0, 22.0)
    reports.wait(lambda r: near(r.temperature_centi, 33.0), "33 degC")
    board.set_thermometer_fault(fault)
    reads = board.thermometer().reads
    link.set_target([3000, -2000, 1000])              # about a second at 4000 steps/s
    wait_until(lambda: board.steps() == (3000, -2000, 1000), DEADLINE, "the target in STEP pulses")
    wait_until(lambda: link.target_acked, DEADLINE, "the target acknowledged")
    moving = [r for r in reports.items if r.flags & FLAG_MOVING]
    assert moving and all(near(r.temperature_centi, 33.0) for r in moving)
    answered = board.thermometer().reads - reads
    if fault == "off":
        assert answered >= 10 and not any(r.flags & FLAG_THERMO for r in moving)
    else:
        assert answered == 0 and moving[-1].flags & FLAG_THERMO
    assert link.ping() < 0.5
    time.sleep(0.2)
    assert board.steps() == (3000, -2000, 1000)       # holding: nothing more moved


@pytest.mark.slow
@pytest.mark.emulator
def test_the_feeders_world_reaches_the_report():
    """With the sim:// device's sensor feeder running, the report follows the world's object temperature."""
    lk = _open_link(stop_feeder=False)
    try:
        seen = Reports(lk)
        lk.subscribe(20)
        board = lk.board
        expected = board.feeder.sense(board.steps())[1]
        assert board.thermometer().object_c == pytest.approx(expected, abs=0.1)   # the feeder set the part
        seen.wait(lambda r: abs(r.temperature_centi / 100.0 - expected) <= 0.1 and not r.flags & FLAG_THERMO,
                  f"the world's {expected:.2f} degC")
    finally:
        lk.close()


@pytest.mark.slow
@pytest.mark.emulator
def test_the_sensor_node_shows_the_temperature_and_the_fault_flag():
    why = _unavailable()
    if why:
        pytest.skip(f"emulated board unavailable: {why}")
    import flowgraph
    from flowgraph_nodes.live.sharing import shared_links

    g = flowgraph.load({
        "flowgraph": 1, "name": "thermo",
        "nodes": {"sense": {"type": "sensor.in", "params": {"device": "sim://thermo", "period_ms": 20,
                                                             "connect_timeout": DEADLINE}}},
        "outputs": {"temperature": "sense.temperature", "flags": "sense.flags"},
    })
    try:
        board = shared_links["sim://thermo"].board
        board.feeder.stop()
        board.set_thermometer(37.0, 23.0)

        def outputs(pred):
            def check():
                g.tick(0.02)
                t, f = g.outputs["temperature"], g.outputs["flags"]
                return (t, f) if t == t and pred(t, f) else None
            return check

        wait_until(outputs(lambda t, f: abs(t - 37.0) <= 0.011 and not f & FLAG_THERMO), DEADLINE, "37 degC")
        board.set_thermometer_fault("nack")
        board.set_thermometer(40.0, 23.0)
        t, f = wait_until(outputs(lambda t, f: f & FLAG_THERMO), DEADLINE, "flag 32 on sensor.in's flags")
        assert abs(t - 37.0) <= 0.011                  # the last good reading
        board.set_thermometer_fault(None)
        wait_until(outputs(lambda t, f: abs(t - 40.0) <= 0.011 and not f & FLAG_THERMO), DEADLINE, "40 degC")
    finally:
        g.close()
