"""The real control loop driven headlessly by an SDL virtual joystick (pygame's bundled SDL2, dummy video)."""

from __future__ import annotations

import os
from collections.abc import Callable

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import numpy as np
import pytest

from ula import envs
from ula.cli import main
from ula.decoders import bundled
from ula.demos.drawer import drawer_decoder, hooked_reset
from ula.envs import robot
from ula.latent import Decoder
from ula.teleop.backend import SimBackend
from ula.teleop.devices import Action, ScriptedDevice
from ula.teleop.ee_control import EndEffectorMapping
from ula.teleop.gamepad import GamepadConfig, GamepadDevice, KeyboardDevice
from ula.teleop.loop import TeleopConfig, run_session
from ula.teleop.mappings import LatentMapping
from ula.teleop.session_log import SessionLog, read_log
from ula.teleop.virtual_joystick import VirtualGamepad

PAD = GamepadConfig()


@pytest.fixture(scope="module")
def decoder() -> Decoder:
    return drawer_decoder(seed=0)


@pytest.fixture
def pad():
    vpad = VirtualGamepad()
    yield vpad
    vpad.unplug()


def hooked_backend(opening: float = 0.12) -> SimBackend:
    env = envs.make("opening").unwrapped
    return SimBackend(env, hooked_reset(env, opening), seed=0)


def connected_gamepad() -> GamepadDevice:
    dev = GamepadDevice()
    dev.connect()
    return dev


def test_pushing_the_stick_moves_the_drawer_through_the_decoder(decoder, pad, tmp_path):
    openings = {}
    for direction in (1.0, -1.0):
        backend = hooked_backend(0.12)
        mapping = LatentMapping([decoder], backend.env_id, backend.layout)
        dev = connected_gamepad()

        def script(k: int, j: int, direction: float = direction) -> None:
            if j == 0:  # released for two steps (the watchdog arms on a released stick), then held
                pad.set_stick(0.0, direction if 2 <= k < 16 else 0.0)

        log = SessionLog(tmp_path / f"{direction}.jsonl", {"mapping": "latent", "control_hz": 10.0, "deadband": 0.1})
        res = run_session(backend, dev, mapping, config=TeleopConfig(max_steps=18), log=log, on_tick=script)
        assert res.steps == 18 and res.reason == "max_steps"
        openings[direction] = backend.state().obs[7]
        _, steps, _ = read_log(log.path)
        assert steps[5]["u"] == [pytest.approx(direction, abs=1e-3)]  # the virtual stick's value, through SDL
        assert all(np.abs(s["qd_sent"]).max() <= 1.0 + 1e-9 for s in steps)
    # The scripted decoder pulls with z > 0 and pushes with z < 0; each way moves the drawer by centimetres.
    assert openings[1.0] > 0.12 + 0.05
    assert openings[-1.0] < 0.12 - 0.05


def test_unplugging_stops_the_arm_within_one_control_period(decoder, pad):
    backend = hooked_backend(0.12)
    mapping = LatentMapping([decoder], backend.env_id, backend.layout)
    dev = connected_gamepad()
    cfg = TeleopConfig(max_steps=12)
    seen: list[tuple[float, float]] = []
    unplugged_at: list[float] = []

    def script(k: int, j: int) -> None:
        speed = float(np.abs(backend.state().qd).max())
        seen.append((backend.data.time, speed))
        if (k, j) == (1, 0):
            pad.set_stick(0.0, 0.0)
        if (k, j) == (2, 0):
            pad.set_stick(0.0, 1.0)
        if (k, j) == (6, 2):  # mid-period, while the arm is moving
            assert speed > 0.05
            unplugged_at.append(backend.data.time)
            pad.unplug()

    res = run_session(backend, dev, mapping, config=cfg, on_tick=script)
    assert res.steps == 12
    t_unplug = unplugged_at[0]
    after = [(t, s) for t, s in seen if t >= t_unplug + cfg.period - 1e-9]
    assert after and all(s < 1e-2 for _, s in after), after[:3]
    # In fact the stop acts at the next inner step, 20 ms later.
    assert all(s < 1e-2 for t, s in seen if t >= t_unplug + 2 / cfg.inner_hz - 1e-9)


def test_nan_input_never_moves_the_arm(decoder, tmp_path):
    backend = hooked_backend(0.12)
    mapping = LatentMapping([decoder], backend.env_id, backend.layout)
    sticks = [(0.0, 0.0)] + [(np.nan, np.nan), (np.inf, -np.inf), (0.0, np.nan)] * 4
    dev = ScriptedDevice(sticks=sticks)
    log = SessionLog(tmp_path / "nan.jsonl", {"mapping": "latent", "control_hz": 10.0, "deadband": 0.1})
    run_session(backend, dev, mapping, config=TeleopConfig(max_steps=len(sticks), realtime=False), log=log)
    _, steps, _ = read_log(log.path)
    assert all(np.abs(s["qd_sent"]).max() == 0.0 for s in steps)
    assert np.abs(backend.state().qd).max() < 1e-3


def test_decoder_with_huge_outputs_never_exceeds_a_limit(decoder, pad, tmp_path):
    meta = dict(decoder.meta)
    meta["a_std"] = [1e9] * 7  # a broken artifact: outputs of order 1e9 rad/s ...
    broken = Decoder(decoder.net, meta)
    broken.qd_limit = np.full(7, 1e12)  # ... and its own clip (capped at the Panda's limits on load) disabled
    backend = hooked_backend(0.12)
    mapping = LatentMapping([broken], backend.env_id, backend.layout)
    dev = connected_gamepad()
    peak: list[float] = []

    def script(k: int, j: int) -> None:
        peak.append(float(np.max(np.abs(backend.state().qd) / robot.QD_MAX)))
        if j == 0:
            pad.set_stick(0.0, [0.0, 0.0, 1.0, -1.0, 0.7, 1.0, -0.5, 1.0][k % 8])

    log = SessionLog(tmp_path / "huge.jsonl", {"mapping": "latent", "control_hz": 10.0, "deadband": 0.1})
    run_session(backend, dev, mapping, config=TeleopConfig(max_steps=8), log=log, on_tick=script)
    _, steps, _ = read_log(log.path)
    assert max(np.abs(s["qd_cmd"]).max() for s in steps) > 1e6  # the decoder really is broken
    assert all(np.abs(s["qd_sent"]).max() <= 1.0 + 1e-9 for s in steps)
    assert max(peak) < 1.0  # measured joint speeds stay under the Panda's limits
    q = backend.state().q
    assert np.all(q >= robot.Q_MIN) and np.all(q <= robot.Q_MAX)


def test_buttons_toggle_grip_stop_and_quit(decoder, pad, tmp_path):
    backend = hooked_backend(0.12)
    mapping = LatentMapping([decoder, decoder], backend.env_id, backend.layout, names=["a", "b"])
    dev = connected_gamepad()

    def script(k: int, j: int) -> None:
        if j != 0:
            return
        {1: lambda: pad.press(PAD.button_toggle), 2: lambda: pad.press(PAD.button_gripper),
         3: lambda: pad.press(PAD.button_stop), 4: lambda: pad.set_stick(0.0, 1.0),
         6: lambda: pad.set_stick(0.0, 0.0), 7: lambda: pad.press(PAD.button_stop),
         8: lambda: pad.set_stick(0.0, 1.0), 10: lambda: pad.press(PAD.button_quit)}.get(k, lambda: None)()

    log = SessionLog(tmp_path / "b.jsonl", {"mapping": "latent", "control_hz": 10.0, "deadband": 0.1})
    res = run_session(backend, dev, mapping, config=TeleopConfig(max_steps=30), log=log, on_tick=script)
    assert res.reason == "quit" and res.steps == 10
    _, steps, end = read_log(log.path)
    assert end["reason"] == "quit"
    assert [s["mode"] for s in steps[:3]] == ["a", "b", "b"]
    assert steps[2]["gripper"] == "open" and backend.state().gripper_open
    assert all(s["stopped"] and max(map(abs, s["qd_sent"])) == 0 for s in steps[3:7])  # pushed while stopped
    assert not steps[7]["stopped"] and max(map(abs, steps[9]["qd_sent"])) > 0  # released, re-armed, moving


def test_end_effector_session_moves_the_hand_and_keeps_its_height(pad):
    backend = SimBackend(envs.make("opening").unwrapped, {"placement": {"x": 0.66, "y": 0.0, "yaw": 0.0}}, seed=0)
    dev = connected_gamepad()
    z0 = backend.state().ee[2]

    def script(k: int, j: int) -> None:
        if j == 0:
            pad.set_stick(0.0, 0.0 if k < 1 else -1.0)  # linear-xy: down = toward the base

    cfg = TeleopConfig(max_steps=8, realtime=False)
    x0 = backend.state().ee[0]
    run_session(backend, dev, EndEffectorMapping(), config=cfg, on_tick=script)
    st = backend.state()
    assert st.ee[0] < x0 - 0.03 and abs(st.ee[2] - z0) < 0.01  # moved toward the base, kept its height


def test_keyboard_device_reads_posted_key_events():
    import pygame

    dev = KeyboardDevice()
    dev.connect()
    try:
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_UP))
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_TAB))
        s = dev.read()
        assert np.allclose(s.u, [0.0, 1.0]) and s.actions == (Action.TOGGLE,)
        pygame.event.post(pygame.event.Event(pygame.KEYUP, key=pygame.K_UP))
        assert np.allclose(dev.read().u, [0.0, 0.0])
    finally:
        dev.close()


def test_cli_teleop_end_effector_session_and_study_metrics(pad, tmp_path, capsys):
    rc = main(["teleop", "opening", "--mode", "end-effector", "--viewer", "none", "--duration", "0.5",
               "--log-dir", str(tmp_path)])
    assert rc == 0
    logs = list(tmp_path.glob("opening__end-effector__*.jsonl"))
    assert len(logs) == 1
    assert main(["study", "metrics", str(logs[0])]) == 0
    out = capsys.readouterr().out
    assert "Control" in out or "control s" in out


def test_cli_teleop_without_decoder_drives_the_one_that_ships(pad, tmp_path, capsys):
    rc = main(["teleop", "opening", "--viewer", "none", "--duration", "0.5", "--log-dir", str(tmp_path)])
    assert rc == 0
    assert "ships with ula" in capsys.readouterr().out
    (log,) = tmp_path.glob("opening__latent__*.jsonl")
    header, steps, _ = read_log(log)
    assert header["decoders"] == [str(bundled("ula/Opening-v0"))] and steps


def test_missing_gamepad_is_a_clear_error():
    from ula.errors import DeviceError

    with pytest.raises(DeviceError, match="not available"):
        GamepadDevice(GamepadConfig(name_contains="no such pad")).connect()


# A pad numbered unlike the F310 (SDL's own layout for a virtual controller, the stick on the second stick's axes).
OTHER_PAD = {"a": "b0", "b": "b1", "x": "b2", "y": "b3", "back": "b4", "guide": "b5", "start": "b6",
             "leftstick": "b7", "rightstick": "b8", "leftshoulder": "b9", "rightshoulder": "b10", "leftx": "a3",
             "lefty": "a4", "rightx": "a0", "righty": "a1", "lefttrigger": "a2", "righttrigger": "a5"}


def _actions_of(dev: GamepadDevice, pad: VirtualGamepad, button: int) -> tuple[Action, ...]:
    dev.read()
    pad.press(button)
    return dev.read().actions


def test_a_pad_sdl_knows_is_read_through_its_mapping_not_the_f310_indices():
    """Through SDL's game-controller mapping, RB, BACK and START are found whatever the pad's raw numbering; the
    index fields (the F310's) still read a pad the same way with ``mapping = "indices"``."""
    pad = VirtualGamepad(mapping=OTHER_PAD)
    try:
        dev = GamepadDevice()
        dev.connect()
        assert dev.layout == "SDL mapping"
        assert _actions_of(dev, pad, 10) == (Action.TOGGLE,)  # its right shoulder
        assert _actions_of(dev, pad, 4) == (Action.RESET,) and _actions_of(dev, pad, 6) == (Action.QUIT,)
        assert _actions_of(dev, pad, 5) == ()  # the F310's RB index is this pad's guide button: nothing
        pad.set_axis(3, 0.5)  # this pad's left stick x
        pad.set_axis(4, -1.0)  # and y, pushed up
        pad.set_axis(0, 0.9)  # the F310's stick axis: this pad's right stick, not read
        sample = dev.read()
        np.testing.assert_allclose(sample.raw, [0.5, 1.0], atol=1e-4)
        by_index = GamepadDevice(GamepadConfig(mapping="indices"))
        by_index.connect()
        assert by_index.layout == "button indices" and _actions_of(by_index, pad, 5) == (Action.TOGGLE,)
        np.testing.assert_allclose(by_index.read().raw, [0.9, 0.0], atol=1e-4)
        pad.unplug()
        assert not dev.read().connected  # unplugged: the mapping path reports it as the index path does
    finally:
        pad.unplug()
    other = VirtualGamepad()  # another pad plugged in: pygame may choke once on the first one's leftover events
    try:
        replugged = GamepadDevice()
        replugged.connect()
        reads = [replugged.read() for _ in range(3)]  # never raises: at worst a read that counts as disconnected
        assert reads[-1].connected and not reads[-1].actions
    finally:
        other.unplug()
        VirtualGamepad().unplug()  # the F310 mapping back for the other tests' virtual pads


class _ScriptedPad(GamepadDevice):
    """The real gamepad device over the virtual pad, which a script works just before given reads."""

    def __init__(self, script: dict[int, Callable[[], None]]) -> None:
        super().__init__()
        self.script, self.reads = script, 0

    def read(self):
        self.script.get(self.reads, lambda: None)()
        self.reads += 1
        return super().read()


def test_household_session_toggles_two_latent_spaces_with_the_gamepad_in_the_browser_view(
        pad, tmp_path, decoder_factory):
    """`ula teleop household --decoder A --decoder B --viewer web`: RB switches between the two latent spaces,
    A works the gripper, and the page is served frames."""
    from ula.teleop.session import SessionConfig, teleop

    space_a = decoder_factory(envs.make("household"), seed=1).save(tmp_path / "space_a.pt")
    space_b = decoder_factory(envs.make("household-carry"), seed=2).save(tmp_path / "space_b.pt")
    n = TeleopConfig().n_inner  # device reads per decision
    # The stick starts released (the watchdog arms; a first read lost to pygame after the earlier tests' pads were
    # unplugged costs one decision) and is pushed from decision 2 on; RB at decision 3, A at 5, RB again at 7.
    script = {2 * n: lambda: pad.set_stick(0.0, 1.0), 3 * n: lambda: pad.press(PAD.button_toggle),
              5 * n: lambda: pad.press(PAD.button_gripper), 7 * n: lambda: pad.press(PAD.button_toggle)}
    config = SessionConfig(env="household", decoders=(space_a, space_b), viewer="web", log_dir=tmp_path,
                           loop=TeleopConfig(realtime=False, max_steps=10))
    said: list[str] = []
    result = teleop(config, said.append, device=_ScriptedPad(script))
    assert result.reason == "max_steps" and result.frames > 0
    assert any("browser view at http://localhost:" in line for line in said)
    header, steps, _ = read_log(result.log_path)
    assert header["env_id"] == "ula/Household-v0" and header["modes"] == ["space_a", "space_b"]
    assert [s["mode"] for s in steps] == ["space_a"] * 3 + ["space_b"] * 4 + ["space_a"] * 3
    grips = [s["gripper"] for s in steps]
    assert len(set(grips[:5])) == 1 and set(grips[5:]) == {"open" if grips[0] == "closed" else "closed"}
    assert all(max(map(abs, s["qd_sent"])) > 0 for s in steps[2:])  # the stick drives the arm in both spaces


def test_latent_spaces_named_after_files_are_told_apart():
    """Two runs' `ours.pt` (the household's two spaces) get the path parts that tell them apart in the overlay."""
    from ula.teleop.session import decoder_names

    assert decoder_names(["a/space_a.pt", "b/space_b.pt"]) == ["space_a", "space_b"]
    assert decoder_names(["runs/household_s0/decoders/ours.pt", "runs/household_carry_s0/decoders/ours.pt"]) == [
        "household_s0/decoders/ours", "household_carry_s0/decoders/ours"]
    assert decoder_names(["x/ours.pt", "x/ours.pt"]) == ["x/ours (1)", "x/ours (2)"]
    assert decoder_names(["ours.pt"]) == ["ours"]
