"""The console's control panel: session buttons and status, control law and its
parameters, environment toggles.

The parameter inputs are built from the law's `ParamSpec`s (6-vectors as a translation and
a rotation vector3, each with its unit) and rebuilt when the law changes. Callbacks run on
viser's event loop (`async def`, in order) and only forward to the session's validated
inputs (`set_control`, `set_environment`) or hand slow actions (reset, pause) to a worker.
A value set from the server fires the callback with `client=None`: those are ignored, so
pushing state to the GUI never loops back into the session.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import viser

from telesar.control import registry
from telesar.control.base import ParamSpec
from telesar.errors import TelesarError
from telesar.sim.session import Session

#: Parameters shown as the target impedance; the others are the law's gains.
IMPEDANCE_PARAMS = ("M", "B", "K")
#: Range [m] of the wall slider (Session.set_environment accepts 0.2..0.9 m).
WALL_X_RANGE = (0.2, 0.9)


class Actions(Protocol):
    """What the panel's callbacks may ask of the viewer."""

    def rejected(self, client: viser.ClientHandle | None, what: str, exc: Exception) -> None: ...
    def submit(self, fn: Callable[[], object]) -> None: ...
    def control_requested(self) -> None: ...
    def environment_requested(self) -> None: ...
    def may_drive(self, client: viser.ClientHandle | None) -> None: ...
    def take_control(self, client: viser.ClientHandle, take: bool) -> None: ...


def set_value(handle: Any, value: Any) -> None:
    """Set a GUI input's value from the server (its callbacks then see client=None)."""
    handle.value = value


def send_prop(handle: Any, name: str, value: Any) -> None:
    """Set a GUI element's prop `name` to `value`, already of the prop's type (e.g. a
    tuple of float64 arrays for a chart's data), for per-frame updates.

    The public setter casts the value (a copy of every array), compares it with the old
    one and queues a `GuiUpdateMessage`; this queues the same message (viser 1.1.1's
    `_queue_update`, so late joiners see the same state) and keeps the handle's props in
    step. Without that hook it falls back to the setter."""
    impl, queue = getattr(handle, "_impl", None), getattr(handle, "_queue_update", None)
    if impl is None or not callable(queue) or not hasattr(impl.props, name):
        setattr(handle, name, value)
        return
    if impl.removed:
        return  # a removed element takes no updates (the setter raises)
    setattr(impl.props, name, value)
    queue(name, value)


def send_markdown(handle: Any, text: str) -> None:
    """A markdown element's content (`send_prop`; `text` must hold no image links)."""
    if hasattr(handle, "_content"):
        handle._content = text
        send_prop(handle, "_markdown", text)
    else:
        handle.content = text


def _step(values: Sequence[float], hi: float) -> float:
    """An input step [unit] two decades below the smallest non-zero default."""
    nonzero = [abs(v) for v in values if v]
    ref = min(nonzero) if nonzero else (abs(hi) or 1.0) / 100.0
    return 10.0 ** (math.floor(math.log10(ref)) - 2)


@dataclass
class ParamInputs:
    """The inputs of one parameter: [translation, rotation] vector3s or one number."""

    spec: ParamSpec
    handles: list[Any]

    def value(self) -> list[float]:
        if self.spec.size == 6:
            return [float(v) for v in (*self.handles[0].value, *self.handles[1].value)]
        return [float(self.handles[0].value)]

    def show(self, value: Sequence[float]) -> None:
        if self.spec.size == 6:
            set_value(self.handles[0], tuple(float(v) for v in value[:3]))
            set_value(self.handles[1], tuple(float(v) for v in value[3:6]))
        else:
            set_value(self.handles[0], float(value[0]))


def _add_param(gui: viser.GuiApi, spec: ParamSpec, value: Sequence[float]) -> ParamInputs:
    hint = f"{spec.description} ({spec.allowed()})" if spec.description else spec.allowed()
    if spec.size == 6:
        handles = []
        for part, sl, lo, hi, unit in (
            ("translation", slice(0, 3), spec.lo, spec.hi, spec.unit),
            ("rotation", slice(3, 6), spec.lo_rot, spec.hi_rot, spec.unit_rot),
        ):
            x, y, z = (float(x) for x in value[sl])
            v = (x, y, z)
            handles.append(
                gui.add_vector3(
                    f"{spec.name} {part} [{unit}]",
                    v,
                    min=(lo,) * 3,
                    max=(hi,) * 3,
                    step=_step(spec.default[sl], hi),
                    hint=hint,
                )
            )
        return ParamInputs(spec, handles)
    v0 = float(value[0])
    number = gui.add_number(
        f"{spec.name} [{spec.unit}]",
        min(max(v0, spec.lo), spec.hi),
        min=spec.lo,
        max=spec.hi,
        step=_step(spec.default, spec.hi),
        hint=hint,
    )
    set_value(number, v0)
    return ParamInputs(spec, [number])


class ControlPanel:
    """The GUI panel of one session (shared by all of its viewers)."""

    def __init__(
        self,
        server: viser.ViserServer,
        session: Session,
        actions: Actions,
        pause: Callable[[], None],
        resume: Callable[[], None],
        reset: Callable[[], None],
        is_paused: Callable[[], bool],
    ) -> None:
        self.server = server
        self.session = session
        self.actions = actions
        self._pause, self._resume, self._reset, self._is_paused = pause, resume, reset, is_paused
        self.estop_latched = False
        self._run_state: tuple[bool, bool] | None = None
        gui = server.gui
        snap = session.snapshot()

        with gui.add_folder("Session", order=0):
            self.status = gui.add_markdown("starting…")
            self.reset_button = gui.add_button(
                "Reset", icon=viser.Icon.REFRESH, hint="back to the home pose, t = 0"
            )
            self.pause_button = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self.estop_button = gui.add_button(
                "E-stop",
                color="red",
                icon=viser.Icon.HAND_STOP,
                hint="stop the arms (until the safety stop exists: pause)",
            )
            self.take_button = gui.add_button(
                "Take control", hint="take the control lock: drive this session from this viewer"
            )
            self.release_button = gui.add_button("Release control", hint="give the control lock back")
        self.take_button.on_click(self._on_take)
        self.release_button.on_click(self._on_release)
        self.reset_button.on_click(self._on_reset)
        self.pause_button.on_click(self._on_pause)
        self.estop_button.on_click(self._on_estop)

        with gui.add_folder("Control law", order=2):
            titles = "; ".join(f"{n}: {registry.load(n).title}" for n in registry.names())
            self.law = gui.add_dropdown("law", registry.names(), initial_value=snap.law, hint=titles)
        self.law.on_update(self._on_law)
        self.params: dict[str, ParamInputs] = {}
        self._param_folders: list[viser.GuiFolderHandle] = []
        self.shown_law = ""
        self.show_control(snap.law, snap.params)

        env = snap.environment
        has_partner = session.rig.partner_mocap >= 0
        with gui.add_folder("Environment", order=4):
            self.wall = gui.add_checkbox("wall", env.wall)
            self.wall_x = gui.add_slider(
                "wall face x [m]",
                *WALL_X_RANGE,
                0.005,
                float(env.wall_x),
                hint="x of the wall face in the slave's shoulder frame",
            )
            self.weight = gui.add_checkbox("0.5 kg forearm weight", env.forearm_weight)
            self.partner = gui.add_checkbox(
                "handshake partner",
                env.partner,
                disabled=not has_partner,
                hint=None if has_partner else "this scenario has no partner",
            )
        for key, handle in (
            ("wall", self.wall),
            ("wall_x", self.wall_x),
            ("forearm_weight", self.weight),
            ("partner", self.partner),
        ):
            handle.on_update(self._env_callback(key))
        # The network folder (issue 10): telesar.viz.network_panel.
        from telesar.viz.network_panel import NetworkPanel

        self.network = NetworkPanel(server, session, actions.rejected)

    # -- pushing state (frame thread) ---------------------------------------------------------
    def show_control(self, law: str, params: Mapping[str, Sequence[float]]) -> None:
        """Show a law and its parameters; rebuilds the inputs when the law changed."""
        set_value(self.law, law)
        if law != self.shown_law:
            self._build_params(law, params)
        for name, value in params.items():
            if name in self.params:
                self.params[name].show(value)

    def _build_params(self, law: str, params: Mapping[str, Sequence[float]]) -> None:
        for folder in self._param_folders:
            folder.remove()
        self._param_folders, self.params = [], {}
        specs = registry.load(law).param_specs
        gui = self.server.gui
        groups = (
            ("Target impedance (M, B, K)", [s for s in specs if s.name in IMPEDANCE_PARAMS]),
            ("Gains", [s for s in specs if s.name not in IMPEDANCE_PARAMS]),
        )
        for i, (title, group) in enumerate(groups):
            if not group:
                continue
            with gui.add_folder(title, order=3 + 0.1 * i) as folder:
                for spec in group:
                    inputs = _add_param(gui, spec, params.get(spec.name, spec.default))
                    for h in inputs.handles:
                        h.on_update(self._param_callback(law, spec.name))
                    self.params[spec.name] = inputs
            self._param_folders.append(folder)
        self.shown_law = law

    def show_environment(self, env: Mapping[str, Any]) -> None:
        set_value(self.wall, bool(env["wall"]))
        set_value(self.wall_x, float(env["wall_x"]))
        set_value(self.weight, bool(env["forearm_weight"]))
        set_value(self.partner, bool(env["partner"]))

    def show_run_state(self, paused: bool, estopped: bool = False) -> None:
        """Pause/Resume and E-stop labels (sent only on change: an icon costs ~0.2 ms). A
        resume (from here or REST) releases the pause-based e-stop latch."""
        if self._run_state is not None and self._run_state[0] and not paused:
            self.estop_latched = False
        state = (paused, self.estop_latched or estopped)
        if state == self._run_state:
            return
        self._run_state = state
        self.pause_button.label = "Resume" if paused else "Pause"
        self.pause_button.icon = viser.Icon.PLAYER_PLAY if paused else viser.Icon.PLAYER_PAUSE
        self.estop_button.label = (
            "E-stop (latched)" if estopped else "E-stop (latched: paused)" if self.estop_latched else "E-stop"
        )

    # -- callbacks (viser's event loop) -------------------------------------------------------
    async def _on_law(self, event: viser.GuiEvent) -> None:
        if event.client is None or self.law.value == self.shown_law:
            return
        try:
            self.actions.may_drive(event.client)
            self.session.set_control(law=self.law.value)
        except (TelesarError, KeyError, ValueError) as exc:
            self.actions.rejected(event.client, "control law", exc)
            return
        self.actions.control_requested()

    def _param_callback(self, law: str, name: str) -> Callable[[viser.GuiEvent], Any]:
        async def on_update(event: viser.GuiEvent) -> None:
            if event.client is None or law != self.shown_law or name not in self.params:
                return
            try:
                self.actions.may_drive(event.client)
                self.session.set_control(law=law, params={name: self.params[name].value()})
            except (TelesarError, KeyError, ValueError) as exc:
                self.actions.rejected(event.client, name, exc)
                return
            self.actions.control_requested()

        return on_update

    def _env_callback(self, key: str) -> Callable[[viser.GuiEvent], Any]:
        async def on_update(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            try:
                self.actions.may_drive(event.client)
                self.session.set_environment(**{key: event.target.value})
            except (TelesarError, KeyError, ValueError) as exc:
                self.actions.rejected(event.client, key, exc)
                return
            self.actions.environment_requested()

        return on_update

    async def _on_reset(self, event: viser.GuiEvent) -> None:
        if self._driving(event, "reset"):
            self.actions.submit(self._reset)

    async def _on_pause(self, event: viser.GuiEvent) -> None:
        if self._driving(event, "pause"):
            self.actions.submit(self._resume if self._is_paused() else self._pause)

    def _driving(self, event: viser.GuiEvent, what: str) -> bool:
        """Pause and Reset obey the control lock like every other input."""
        try:
            self.actions.may_drive(event.client)
        except TelesarError as exc:
            self.actions.rejected(event.client, what, exc)
            return False
        return True

    async def _on_take(self, event: viser.GuiEvent) -> None:
        if event.client is not None:
            self.actions.take_control(event.client, True)

    async def _on_release(self, event: viser.GuiEvent) -> None:
        if event.client is not None:
            self.actions.take_control(event.client, False)

    async def _on_estop(self, event: viser.GuiEvent) -> None:
        estop = getattr(self.session, "estop", None)
        if callable(estop):
            self.actions.submit(estop)
            return
        self.estop_latched = True  # no safety stop yet: pause, and say so
        self.actions.submit(self._pause)
