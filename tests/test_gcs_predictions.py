"""The ground station shows single-flight predictions (Textual pilot, no link): the browser's
cell details and band glyphs, the label list, the intent query (``surely``), the live panel; a
file without predictions still works and says so."""

from __future__ import annotations

import re

import numpy as np
import pytest
from support import PUBLISHED  # tests/ on sys.path
from textual.widgets import Label, OptionList

from gcs.app import GcsApp
from gcs.live import Band, bands_of, compact
from gcs.repertoire_view import LabelScreen, QueryScreen, RepertoireView
from gcs.widgets.panels import DescriptorPanel, DescriptorRow
from repertoires.repertoire import Predictions, Repertoire


def with_block(rep: Repertoire) -> Repertoire:
    """The published repertoire with a made-up but valid prediction block: mean = the stored
    mean pulled 0.05 towards 0.5, band +-0.05 around it, except every 7th elite whose network
    band is 0.5 wide (more than a third of the axis)."""
    d = np.array(rep.elites.descriptor)
    mean = d + 0.05 * np.sign(0.5 - d)
    q10, q90 = np.clip(mean - 0.05, 0, None), mean + 0.05
    q10[::7, 1] = np.clip(mean[::7, 1] - 0.25, 0, None)
    q90[::7, 1] = q10[::7, 1] + 0.5
    return rep.with_predictions(Predictions(mean=mean, q10=q10, q90=q90,
                                            evals=np.full(len(rep), 100), seed=0))


@pytest.fixture(scope="module")
def plain() -> Repertoire:
    return Repertoire.load(PUBLISHED).with_predictions(None)


@pytest.fixture(scope="module")
def predicted(plain: Repertoire) -> Repertoire:
    return with_block(plain)


def _labels(screen) -> list[str]:  # noqa: ANN001
    return [str(lab.render()) for lab in screen.query(Label)]


def _options(ol: OptionList) -> list[str]:
    return [str(ol.get_option_at_index(i).prompt) for i in range(ol.option_count)]


async def test_browser_shows_bands_and_marks_wide_ones(predicted: Repertoire) -> None:
    app = GcsApp(repertoire=predicted, clock=lambda: 0.0, live_timers=False)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("3")
        view = app.query_one(RepertoireView)
        e = predicted.elites
        wide_row = 7 * 3  # a wide one (every 7th)
        view.jump(int(e.index[wide_row]))
        await pilot.pause()
        text = view.render().plain
        el = predicted.flat(int(e.index[wide_row]))
        p = el.prediction
        assert p.wide.tolist() == [False, True, False]
        assert "1 flight q10-q90 !" in text
        assert f"N {compact(p.mean[1])} {compact(p.q10[1])}-{compact(p.q90[1])}!" in text
        assert f"E {compact(p.mean[0])} {compact(p.q10[0])}-{compact(p.q90[0])} " in text
        assert "filed " + " ".join(compact(x) for x in el.descriptor) in text
        assert "no predictions" not in text
        # b: the grid glyphs become the bands ('!' wide, 'o' narrow), b again: fitness
        await pilot.press("b")
        assert view.show_bands
        bands = view.render().plain
        grid_rows = bands.splitlines()[1:1 + predicted.dims[0]]
        assert any("!" in r for r in grid_rows) and any("o" in r for r in grid_rows)
        assert "!=wide" in bands
        lines = bands.splitlines()
        head = next(i for i, line in enumerate(lines) if line.startswith("expl ^  slice"))
        glyphs = "".join(line[6:] for line in lines[head + 1:] if re.match(r"^ *\d+  ", line))
        # the full-resolution slice shows every elite of the slice: '!' exactly for the wide
        ce, _, cl = view.cursor
        wide = predicted.wide_bands.any(axis=1)
        in_slice = (e.cells[:, 0] == ce) & (e.cells[:, 2] == cl)
        assert len(glyphs) == predicted.dims[1]
        assert glyphs.count("!") == int(np.sum(wide & in_slice)) > 0
        assert glyphs.count("o") == int(np.sum(~wide & in_slice))
        await pilot.press("b")
        assert not view.show_bands and "!=wide" not in view.render().plain


async def test_label_list_and_query_show_bands(predicted: Repertoire) -> None:
    app = GcsApp(repertoire=predicted, clock=lambda: 0.0, live_timers=False)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("3", "g")
        assert isinstance(app.screen, LabelScreen)
        texts = _labels(app.screen)
        assert any("one flight: mean and q10-q90; ! = band wider than 1/3" in t for t in texts)
        assert any("expl q10-q90" in t for t in texts)
        opts = _options(app.screen.query_one(OptionList))
        assert len(opts) == len(predicted.labels)
        assert all(o.count("-") >= 3 for o in opts)  # three bands per line
        await pilot.press("escape", "slash")
        assert isinstance(app.screen, QueryScreen)
        # the query goes by the prediction means ...
        await pilot.press(*"network >= 0.7, most exploration", "enter")
        await pilot.pause()
        rows = _options(app.screen.query_one("#results", OptionList))
        assert rows
        best = int(app.screen.query_one("#results", OptionList).get_option_at_index(0).id)
        assert predicted.flat(best).expected[1] >= 0.7
        # ... and 'surely' by the band: q10 >= 0.7
        screen = app.screen
        got = screen.run_query("surely network >= 0.7")
        assert got and all(predicted.flat(i).prediction.q10[1] >= 0.7 for i in got)
        assert "for: surely network >= 0.7" in str(screen.query_one("#query-status",
                                                                     Label).render())


async def test_live_panel_shows_the_band(predicted: Repertoire) -> None:
    app = GcsApp(repertoire=predicted, clock=lambda: 0.0, live_timers=False)
    async with app.run_test(size=(80, 24)) as pilot:
        el = predicted[next(iter(predicted.labels))]
        app.chosen_cell = el.index
        for v in (0.0, 0.5, 0.99):
            app.live.exploration.append(v)
            app.live.network.append(v)
        app.refresh_view()
        await pilot.pause()
        panel = app.query_one(DescriptorPanel)
        title = str(panel.query_one("#dtitle", Label).render())
        assert "live vs 1-flight band" in title and el.label in title
        row = str(panel.query_one("#d-network", DescriptorRow).query_one(".dvalue",
                                                                         Label).render())
        b = bands_of(el)["network"]
        assert row == f" 0.99 .. | {b.text()}"  # the flight's descriptor is not there yet
        loc = str(panel.query_one("#d-localization", DescriptorRow).query_one(
            ".dvalue", Label).render())
        assert loc.startswith("  --     | .")  # no live value: no lo/in/hi
        app.live.flight.final = np.array([0.0, 0.99, 0.5])  # the end snapshot is taken
        app.refresh_view()
        await pilot.pause()
        row = str(panel.query_one("#d-network", DescriptorRow).query_one(".dvalue",
                                                                         Label).render())
        assert row == f" 0.99 hi | {b.text()}"


async def test_without_predictions_it_says_so(plain: Repertoire) -> None:
    app = GcsApp(repertoire=plain, clock=lambda: 0.0, live_timers=False)
    async with app.run_test(size=(80, 24)) as pilot:
        el = plain[next(iter(plain.labels))]
        app.chosen_cell = el.index
        app.live.network.append(0.3)
        app.refresh_view()
        await pilot.pause()
        panel = app.query_one(DescriptorPanel)
        assert str(panel.query_one("#dtitle", Label).render()).endswith("live vs filed mean")
        row = str(panel.query_one("#d-network", DescriptorRow).query_one(".dvalue",
                                                                         Label).render())
        assert row == f" 0.30    | filed {el.descriptor[1]:.2f}"
        await pilot.press("3")
        view = app.query_one(RepertoireView)
        view.jump(el.index)
        await pilot.pause()
        text = view.render().plain
        assert "no predictions" in text and "b: bands" not in text
        await pilot.press("b")
        await pilot.pause()
        assert not view.show_bands
        assert any("no predictions in this repertoire" in str(n.message)
                   for n in app._notifications)
        await pilot.press("slash", *"surely network >= 0.7", "enter")
        await pilot.pause()
        status = str(app.screen.query_one("#query-status", Label).render())
        assert "'surely' needs single-flight predictions" in status
        assert any("filed evolution means: no predictions in this file" in t
                   for t in _labels(app.screen))
        app.screen.run_query("network >= 0.7")
        rows = _options(app.screen.query_one("#results", OptionList))
        assert rows and all("-" not in r for r in rows)  # no bands, the filed means
        assert any("(filed means)" in t for t in _labels(app.screen))


def test_band_of_an_elite(predicted: Repertoire, plain: Repertoire) -> None:
    el = predicted.flat(int(predicted.elites.index[0]))
    b = bands_of(el)["network"]
    p = el.prediction
    assert (b.mean, b.lo, b.hi, b.wide, b.predicted) == (p.mean[1], p.q10[1], p.q90[1], True,
                                                         True)  # row 0 is one of the wide
    assert isinstance(b, Band) and np.isnan(b.std)  # the published file has no stds
    f = bands_of(plain.flat(int(plain.elites.index[0])))
    assert not f["network"].predicted and f["network"].lo is None


async def test_live_panel_judges_exploration_by_the_flight_not_by_its_first_minutes(
        predicted: Repertoire) -> None:
    """Mid-flight no verdict (``..``; the early swarm has a low exploration count and has not
    spread out) and the title says how far the flight is; once the end snapshot is taken the
    flight's own descriptors are shown and judged (``lo`` / ``in`` / ``hi``), not the live
    values, which go on growing while the swarm flies on."""
    app = GcsApp(repertoire=predicted, clock=lambda: 0.0, live_timers=False)
    async with app.run_test(size=(100, 24)) as pilot:
        el = next(e for e in map(predicted.__getitem__, predicted.labels)
                  if bands_of(e)["exploration"].lo > 0.0)  # a band a flight can fall below
        b = bands_of(el)["exploration"]
        app.chosen_cell = el.index
        app.fleet._vehicle(1, 0.0).active_cell = el.index  # one vehicle flying it
        app.live.elapsed_s = 120.0
        app.live.exploration.append(0.0)
        app.live.network.append(0.0)
        app.refresh_view()
        await pilot.pause()
        panel = app.query_one(DescriptorPanel)

        def row(name: str) -> str:
            return str(panel.query_one(f"#d-{name}", DescriptorRow).query_one(
                ".dvalue", Label).render())

        assert row("exploration") == f" 0.00 .. | {b.text()}"
        assert row("network") == f" 0.00 .. | {bands_of(el)['network'].text()}"
        title = str(panel.query_one("#dtitle", Label).render())
        assert f"t 120/{app.live.end_s:.0f} s" in title
        # the end snapshot is taken: the flight's descriptors, judged for good
        app.live.flight.final = np.array([b.lo / 2, 0.5, 0.5])
        app.live.exploration.append(0.99)  # the live count goes on
        app.refresh_view()
        await pilot.pause()
        assert row("exploration") == f" {b.lo / 2:.2f} lo | {b.text()}"
        assert f"final at {app.live.end_s:.0f} s" in str(panel.query_one("#dtitle",
                                                                           Label).render())


async def test_live_panel_shows_no_band_for_a_cell_of_another_repertoire(
        predicted: Repertoire) -> None:
    """Nodes that say they carry another repertoire (``REP_ID``) fly another file's controller
    under the same cell index: the panel names their repertoire and shows no band of ours."""
    app = GcsApp(repertoire=predicted, clock=lambda: 0.0, live_timers=False)
    async with app.run_test(size=(120, 24)) as pilot:
        el = predicted[next(iter(predicted.labels))]
        other = (predicted.repertoire_id + 1) % (1 << 24)
        v = app.fleet._vehicle(1, 0.0)
        v.active_cell, v.repertoire_id = el.index, other
        app.live.network.append(0.5)
        app.refresh_view()
        await pilot.pause()
        panel = app.query_one(DescriptorPanel)
        title = str(panel.query_one("#dtitle", Label).render())
        assert f"the nodes fly repertoire 0x{other:06x}, not this one" in title
        row = str(panel.query_one("#d-network", DescriptorRow).query_one(".dvalue",
                                                                         Label).render())
        assert row == " 0.50    | rep  --"
        v.repertoire_id = predicted.repertoire_id  # ours after all: the band is back
        app.refresh_view()
        await pilot.pause()
        assert "live vs 1-flight band" in str(panel.query_one("#dtitle", Label).render())


async def test_operator_is_warned_once_of_nodes_carrying_another_repertoire(
        predicted: Repertoire, tmp_path) -> None:  # noqa: ANN001
    """Before any selection: the ground station hears the nodes' REP_ID, warns once (a
    notification naming the vehicles and both repertoires, and an audit line), and not again
    on every refresh."""
    import json

    audit = tmp_path / "gcs.audit.jsonl"
    app = GcsApp(repertoire=predicted, clock=lambda: 0.0, live_timers=False, audit_path=audit)
    async with app.run_test(size=(120, 24)) as pilot:
        other = (predicted.repertoire_id + 1) % (1 << 24)
        for s in (2, 3):
            app.fleet._vehicle(s, 0.0).repertoire_id = other
        app.fleet._vehicle(4, 0.0).repertoire_id = predicted.repertoire_id
        for _ in range(3):
            app.refresh_view()
            await pilot.pause()
        warned = [str(n.message) for n in app._notifications
                  if "carry repertoire" in str(n.message)]
        assert warned == [f"vehicle(s) 2,3 carry repertoire 0x{other:06x}, not this one "
                          f"(0x{predicted.repertoire_id:06x}): selections from here will be "
                          "refused; run the ground station with --repertoire set to the "
                          "nodes' file"]
    app.audit.close()
    rec = [json.loads(x) for x in audit.read_text().splitlines()]
    assert [(r["vehicles"], r["repertoire_ids"]) for r in rec
            if r["event"] == "repertoire_mismatch"] == [([2, 3], [other])]
