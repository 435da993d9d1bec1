"""The fleet view's part of :class:`gcs.app.GcsApp`: laying it out for the terminal
(:func:`gcs._layout.fleet_layout`), the table's filter, the board's pick and the live-descriptor
panel. A mixin because Textual finds actions (``action_*``) and message handlers (``on_*``) by
name on the App's classes; it uses the app's model and widgets (``self.fleet``, ``self._q`` ...)
and has no state of its own. Private: only :class:`gcs.app.GcsApp` uses it.
"""

from __future__ import annotations

from collections import Counter

from textual.widgets import Input

from ._layout import LAYOUT_MODES, fleet_layout
from .live import AXES, bands_of
from .widgets.fleet_board import FleetBoard, board_height
from .widgets.fleet_table import COMPACT_WIDTH, FULL_WIDTH, FleetFilter, FleetTable
from .widgets.panels import DescriptorPanel
from .widgets.swarm_map import SwarmMap


class FleetViewControls:
    """Mixin of :class:`gcs.app.GcsApp`: the fleet view's layout, filter, board and
    descriptor panel."""

    def _apply_layout(self) -> None:
        """Lay the fleet view out for the terminal's size and the fleet's (:func:`fleet_layout`);
        only when one of them (or the operator's mode) changed."""
        w, h = self.size
        key = (w, h, len(self.fleet), self.layout_mode)
        if key == self._layout_key:
            return
        self._layout_key = key
        lay = fleet_layout(w, h, len(self.fleet), self.layout_mode,
                           1 if self.replay is not None else 0)
        self.layout = lay
        table = self._q(FleetTable)
        left = self._q("#fleet-left")
        self._q("#minimap", SwarmMap).display = lay.map
        left_w = (COMPACT_WIDTH if lay.compact else FULL_WIDTH) if lay.map else w
        left.styles.width = left_w if lay.map else "1fr"
        board = self._q(FleetBoard)
        board.display = lay.board
        if lay.board:
            board.styles.height = board_height(len(self.fleet), left_w)
        if table.set_compact(lay.compact):
            self._mark_all_dirty()

    def action_layout(self) -> None:
        """Cycle the fleet view's layout mode (auto, table only, map)."""
        i = LAYOUT_MODES.index(self.layout_mode)
        self.layout_mode = LAYOUT_MODES[(i + 1) % len(LAYOUT_MODES)]
        self.notify(f"fleet layout: {self.layout_mode}", timeout=3)
        self.action_view("fleet")

    # ------------------------------------------------------------------ fleet filter
    def on_fleet_table_filter_requested(self, event: FleetTable.FilterRequested) -> None:
        f = self._q(FleetFilter)
        f.display = True
        f.focus()

    def on_input_changed(self, event: Input.Changed) -> None:
        if event.input.id == "fleet-filter":
            if self._q(FleetTable).set_filter(event.value):
                self._mark_all_dirty()
            self.refresh_view()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if event.input.id == "fleet-filter":
            f = self._q(FleetFilter)
            f.display = bool(event.value.strip())
            self._q(FleetTable).focus()

    def on_fleet_filter_cleared(self, event: FleetFilter.Cleared) -> None:
        self._q(FleetFilter).display = False
        if self._q(FleetTable).set_filter(""):
            self._mark_all_dirty()
        self._q(FleetTable).focus()
        self.refresh_view()

    def on_fleet_board_picked(self, event: FleetBoard.Picked) -> None:
        table = self._q(FleetTable)
        try:
            table.move_cursor(row=table.get_row_index(str(event.sysid)))
        except Exception:  # noqa: BLE001 - filtered out of the table
            self.notify(f"vehicle {event.sysid} is hidden by the filter", severity="warning")
            return
        table.focus()

    def _active_cells(self) -> Counter:
        return Counter(v.active_cell for v in self.fleet.vehicles.values()
                       if v.active_cell is not None)

    def _show_descriptors(self, active: Counter) -> None:
        rep = self.repertoire
        cell = active.most_common(1)[0][0] if active else self.chosen_cell
        pred = None
        title = "live descriptors vs the repertoire's prediction: no primitive active"
        ours = rep.repertoire_id if rep is not None else None
        foreign = sorted({v.repertoire_id for v in self.fleet.vehicles.values()
                          if v.active_cell == cell and v.carries_other_repertoire(ours)})
        if cell is not None and rep is not None and foreign:
            # the cell index names another file's controller: no label, no band of ours
            title = (f"#{cell}: the nodes fly repertoire "
                     f"{', '.join(f'0x{i:06x}' for i in foreign)}, not this one "
                     f"(0x{rep.repertoire_id:06x}): no prediction")
        elif cell is not None and rep is not None:
            if rep.has_cell(int(cell)):
                el = rep.flat(int(cell))
                pred = bands_of(el)
                n_on = active.get(cell, 0)
                c = ",".join(map(str, el.cell))
                vs = "1-flight band" if el.prediction is not None else "filed mean"
                title = (f"{el.label + ' ' if el.label else ''}#{cell} ({c}) {n_on} flying, "
                         f"live vs {vs}")
                if n_on:  # how far the flight is: the descriptors are final at the end
                    lv = self.live
                    title += (f", final at {lv.end_s:.0f} s" if lv.final is not None else
                              f", t {lv.elapsed_s:.0f}/{lv.end_s:.0f} s")
            else:
                title = (f"primitive {cell} is EMPTY in repertoire 0x{rep.repertoire_id:06x}: "
                         "the drones fly another repertoire?")
        lv = self.live
        final = None if lv.final is None else dict(zip(AXES, map(float, lv.final),
                                                       strict=True))
        self._q(DescriptorPanel).show(
            title, {"exploration": list(lv.exploration), "network": list(lv.network),
                    "localization": list(lv.localization)}, pred,
            growing=("exploration",), final=final)

