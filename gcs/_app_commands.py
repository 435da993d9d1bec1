"""The commanding part of :class:`gcs.app.GcsApp`: the actions that command vehicles (arm,
take-off, land, RTL, select a primitive, engage, the emergency landing) and the acknowledgement
sweeps they run on a worker (:class:`gcs.commands.Dispatcher`), with the status and notices of
their outcome. A mixin because Textual finds actions (``action_*``) and message handlers by name
on the App's classes; it uses the app's model, dispatcher and selection (``self.fleet``,
``self.dispatcher``, ``self.targets()`` ...) and has no state of its own. Private: only
:class:`gcs.app.GcsApp` uses it.
"""

from __future__ import annotations

import asyncio
import math
from collections import Counter

from mfbase.autopilots import Autopilot

from . import commands as cmd
from ._screens import ConfirmScreen
from .repertoire_view import RepertoireView

#: The actions that command vehicles (disabled while replaying).
_COMMAND_ACTIONS = frozenset({"arm", "disarm", "takeoff", "land", "return_home", "fly_cursor",
                              "engage", "disengage", "emergency_land"})


class CommandActions:
    """Mixin of :class:`gcs.app.GcsApp`: commanding the selection and running the sweeps."""

    def _start(self, specs: list[cmd.CommandSpec], targets: list[int] | None = None,
               chain: bool = False) -> bool:
        """Run sweeps one after the other on a worker; with ``chain`` each next one goes only to
        the vehicles that accepted the previous. False if there is no target (or replaying)."""
        if self._replay_refuses():
            return False
        targets = self.targets() if targets is None else targets
        if not targets:
            self.notify("no vehicle selected (or none heard): nothing sent", severity="warning")
            return False
        self.run_worker(self._run_sweeps(specs, targets, chain), group="commands",
                        exclusive=False)
        return True

    async def _run_sweeps(self, specs: list[cmd.CommandSpec], targets: list[int],
                          chain: bool) -> None:
        try:
            await self._sweeps(specs, targets, chain)
        except Exception as exc:  # noqa: BLE001 - a command failure must not end the UI
            self.audit.write("error", where="command", error=repr(exc))
            self.notify(f"command failed: {exc!r}", severity="error", timeout=10)

    async def _sweeps(self, specs: list[cmd.CommandSpec], targets: list[int],
                      chain: bool) -> None:
        for spec in specs:
            passing: list[int] = []
            if spec.only is not None:
                passing = [s for s in targets if not spec.only(s)]
                targets = [s for s in targets if spec.only(s)]
                if not targets:  # not for any of these: they go on to the next command
                    targets = passing
                    continue
            if spec.broadcast and set(targets) != {v.sysid for v in self.fleet.alive()}:
                spec = cmd.CommandSpec(spec.short, spec.title, spec.command, spec.compid,
                                       spec.params, False, spec.timeout_s, spec.only)
            sweep = self.dispatcher.new_sweep(spec, targets)
            sweep.on_change = lambda ids, sw=sweep: self.fleet.set_ack(
                ids, sw.states.get)
            self.status = f"{spec.title} -> {len(targets)} vehicle(s): waiting for acks..."
            summ = await self.dispatcher.run(sweep)
            self.status = self._summary_text(sweep, summ)
            bad = summ["rejected"] + summ["timeout"]
            if spec.command == cmd.MAV_CMD_SELECT_PRIMITIVE:
                denied = [s for s in summ["rejected"] if sweep.states[s].result == "DENIED"]
                if denied:
                    rid = self.repertoire.repertoire_id if self.repertoire else 0
                    self.notify(f"{len(denied)} vehicle(s) DENIED primitive "
                                f"{int(spec.params_for(0)[0])}: their onboard repertoire is not "
                                f"0x{rid:06x} or lacks that cell; load the drones' repertoire "
                                "(--repertoire) or update the drones", severity="error",
                                timeout=15)
            elif spec.command == cmd.MAV_CMD_ENGAGE and spec.params_for(0)[0] == 1.0:
                if summ["ok"]:
                    self.live.reset()
            if bad:
                self.notify(self.status, severity="warning", timeout=8)
            else:
                self.notify(self.status, timeout=4)
            if chain:
                targets = sorted(summ["ok"] + passing)
                if not targets:
                    break
                await asyncio.sleep(0.3)

    def _summary_text(self, sweep: cmd.Sweep, summ: dict[str, list[int]]) -> str:
        def ids(xs: list[int]) -> str:
            return ",".join(map(str, xs[:8])) + ("..." if len(xs) > 8 else "")

        parts = [f"{sweep.spec.title}: {len(summ['ok'])}/{len(sweep.targets)} acknowledged"]
        if summ["rejected"]:
            res = Counter(sweep.states[s].result for s in summ["rejected"])
            parts.append(f"rejected {ids(summ['rejected'])} "
                         f"({', '.join(f'{k}' for k in res)})")
        if summ["timeout"]:
            parts.append(f"NO ACK from {ids(summ['timeout'])}")
        return "; ".join(parts)

    def action_arm(self) -> None:
        self._start([cmd.arm(True)])

    def action_disarm(self) -> None:
        self._start([cmd.arm(False)])

    def _takeoff_alt(self, sysid: int) -> float:
        """MAV_CMD_NAV_TAKEOFF param7 for ``--takeoff-alt`` above vehicle ``sysid``'s home:
        AMSL on PX4 (NaN while its home is unknown: PX4's default), above home on ArduPilot."""
        v = self.fleet.get(sysid)
        if v is None:
            return math.nan
        if v.autopilot is not None and not v.autopilot.takeoff_amsl:
            return v.autopilot.takeoff_param7(self.takeoff_alt_m, 0.0)
        if v.home_amsl_m is None:
            return math.nan
        return v.home_amsl_m + self.takeoff_alt_m

    def _autopilot_of(self, sysid: int) -> Autopilot | None:
        v = self.fleet.get(sysid)
        return v.autopilot if v is not None else None

    def action_takeoff(self) -> None:
        """Arm and take off the selection; ArduPilot vehicles are put in GUIDED first (their
        take-off needs it), PX4 ones go straight to arming."""
        guided = cmd.set_mode(self._autopilot_of, lambda ap: ap.takeoff_mode, "MODE",
                              "take-off mode")
        self._start([guided, cmd.arm(True), cmd.takeoff(self._takeoff_alt)], chain=True)

    def _take_over(self, spec: cmd.CommandSpec) -> None:
        """An autopilot mode command that must not be undone by an engaged onboard node: first
        disengage the selection's onboard nodes (short timeout), then send ``spec``."""
        targets = self.targets()
        onboard = any(self.fleet.get(s) is not None and self.fleet.get(s).onboard_last
                      is not None for s in targets)
        specs = [cmd.engage(False, True, timeout_s=1.5)] if onboard else []
        self._start([*specs, spec], targets)

    def action_land(self) -> None:
        self._take_over(cmd.land())

    def action_return_home(self) -> None:
        self._take_over(cmd.return_home())

    def fly(self, flat_index: int) -> bool:
        """Select the primitive at ``flat_index`` on the selection (broadcast + sweep)."""
        rep = self.repertoire
        if rep is None:
            self.notify("no repertoire loaded: cannot pick a primitive", severity="error")
            return False
        if not rep.has_cell(flat_index):
            self.notify(f"cell {flat_index} is empty in this repertoire", severity="error")
            return False
        self.chosen_cell = flat_index
        return self._start([cmd.select_primitive(flat_index, rep.repertoire_id, True)])

    def action_fly_cursor(self) -> None:
        self._q(RepertoireView).action_choose()

    def on_repertoire_view_chosen(self, event: RepertoireView.Chosen) -> None:
        self.fly(event.flat_index)

    def on_repertoire_view_notice(self, event: RepertoireView.Notice) -> None:
        self.notify(event.text, severity=event.severity)

    def action_engage(self) -> None:
        self._start([cmd.engage(True, True)])

    def action_disengage(self) -> None:
        self._start([cmd.engage(False, True)])
    def action_emergency_land(self) -> None:
        if self._replay_refuses():
            return
        everyone = self.fleet.sysids()  # every vehicle ever heard: a packet may get through
        if not everyone:
            self.notify("no vehicle heard: nothing to land", severity="warning")
            return

        def answer(yes: bool | None) -> None:
            if yes:
                # land now; in parallel stop the onboard nodes (which hold when they stop), then
                # land again so that nobody stays holding
                self.audit.write("emergency_land", targets=everyone)
                self._start([cmd.land()], targets=everyone)
                self._start([cmd.engage(False, True, timeout_s=1.5), cmd.land()],
                            targets=everyone)
            else:
                self.notify("emergency landing cancelled")

        self.push_screen(ConfirmScreen(f"EMERGENCY: LAND ALL {len(everyone)} VEHICLES now?"),
                         answer)
