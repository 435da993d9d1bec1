"""The store the robust noise strategies share (:mod:`repertoires.noise`): :class:`DeepArchive`,
genomes with their accumulated simulation statistics, up to ``depth`` per cell, checkpointed as
the ``deep_*`` arrays. Private: import it from :mod:`repertoires.noise`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the CLI imports repertoires.noise for its choices: keep ribs and numba out
    from mfbase.scenario import Scenario


class DeepArchive:
    """Genomes with accumulated descriptor statistics, up to ``depth`` per cell.

    Storage is append-only (slot ``s`` = the ``s``-th genome stored); each genome keeps the sum
    and sum of squares of its simulations' descriptors and their count, so its mean is the
    mean of every simulation it ever had. A *placed* genome sits in the cell of its current mean;
    each cell's list is ordered by fitness (descending), then slot (older first), so the elite of
    a cell is its first genome and a newcomer never displaces an equally fit one.

    Args:
        scenario: binning (its ``archive`` section).
        depth: genomes kept per cell (1 = one elite per cell).
    """

    def __init__(self, scenario: Scenario, *, depth: int) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._scn_archive = scenario.archive
        self._depth = int(depth)
        self._cap = 0
        self._n = 0
        self.genome = np.zeros((0, 32))
        self.fitness = np.zeros(0)
        self.dsum = np.zeros((0, 3))
        self.dsq = np.zeros((0, 3))
        self.count = np.zeros(0, dtype=np.int64)
        self.cell = np.zeros(0, dtype=np.int64)  # placed cell, -1 = not placed
        self._cells: dict[int, list[int]] = {}

    # ---------------------------------------------------------------------------- storage
    @property
    def depth(self) -> int:
        """Genomes kept per cell."""
        return self._depth

    @property
    def size(self) -> int:
        """Slots used (placed or not)."""
        return self._n

    def _grow(self, need: int) -> None:
        if need <= self._cap:
            return
        cap = max(need, 2 * self._cap, 1024)
        for name, shape, dtype in (("genome", (32,), np.float64), ("fitness", (), np.float64),
                                   ("dsum", (3,), np.float64), ("dsq", (3,), np.float64),
                                   ("count", (), np.int64), ("cell", (), np.int64)):
            old = getattr(self, name)
            new = np.zeros((cap, *shape), dtype=dtype)
            if name == "cell":
                new[:] = -1
            new[:old.shape[0]] = old
            setattr(self, name, new)
        self._cap = cap

    def new(self, genomes: np.ndarray, fitness: np.ndarray) -> np.ndarray:
        """Store (B, 32) genomes with their (B,) fitness, unplaced and without samples;
        returns their (B,) slots."""
        b = genomes.shape[0]
        self._grow(self._n + b)
        slots = np.arange(self._n, self._n + b)
        self.genome[slots] = genomes
        self.fitness[slots] = fitness
        self._n += b
        return slots

    def accumulate(self, slots: np.ndarray, per_eval: np.ndarray) -> None:
        """Add row r's simulations ``per_eval[r]`` ((evals, 3)) to genome ``slots[r]``; a slot
        may repeat (several samples), rows are added in order, simulations in order."""
        slots = np.asarray(slots, dtype=np.int64)
        for e in range(per_eval.shape[1]):
            x = per_eval[:, e, :]
            np.add.at(self.dsum, slots, x)
            np.add.at(self.dsq, slots, x * x)
        np.add.at(self.count, slots, per_eval.shape[1])

    def mean(self, slots: Any) -> np.ndarray:
        """(k, 3) descriptor means of ``slots`` (over all their simulations)."""
        s = np.asarray(slots, dtype=np.int64)
        return self.dsum[s] / self.count[s][:, None]

    def std(self, slots: Any) -> np.ndarray:
        """(k, 3) descriptor std (ddof 0) of ``slots``."""
        s = np.asarray(slots, dtype=np.int64)
        m = self.mean(s)
        return np.sqrt(np.maximum(self.dsq[s] / self.count[s][:, None] - m * m, 0.0))

    def cell_of(self, slots: Any) -> np.ndarray:
        """(k,) flat cells of the current means of ``slots``."""
        m = self.mean(slots)
        cells = self._scn_archive.index_of(m).reshape(-1, 3)
        return self._scn_archive.flat_index(cells).astype(np.int64).reshape(-1)

    def samples(self, slot: int, evals: int) -> int:
        """Samples (of ``evals`` simulations) of ``slot``."""
        return int(self.count[slot]) // evals

    # ---------------------------------------------------------------------------- cells
    def elite(self, cell: int) -> int | None:
        """Slot of the fittest genome placed in ``cell``, or None."""
        members = self._cells.get(int(cell))
        return members[0] if members else None

    def members(self, cell: int) -> list[int]:
        """Slots placed in ``cell``, fittest first (a copy)."""
        return list(self._cells.get(int(cell), ()))

    def occupied(self) -> np.ndarray:
        """(C,) int64 occupied flat cells, ascending."""
        return np.array(sorted(self._cells), dtype=np.int64)

    def elite_slots(self) -> np.ndarray:
        """(C,) slots of every cell's elite, in ascending cell order."""
        return np.array([self._cells[c][0] for c in sorted(self._cells)], dtype=np.int64)

    def place(self, slot: int) -> int | None:
        """Place ``slot`` in the cell of its current mean; if the cell then holds more than
        ``depth`` genomes the least fit (newest among equals) is dropped. Returns the dropped
        slot (possibly ``slot`` itself) or None."""
        slot = int(slot)
        c = int(self.cell_of([slot])[0])
        members = self._cells.setdefault(c, [])
        f = self.fitness[slot]
        i = 0
        while i < len(members) and (self.fitness[members[i]] > f
                                    or (self.fitness[members[i]] == f and members[i] < slot)):
            i += 1
        members.insert(i, slot)
        self.cell[slot] = c
        if len(members) > self._depth:
            out = members.pop()
            self.cell[out] = -1
            return out
        return None

    def unplace(self, slot: int) -> None:
        """Take ``slot`` out of its cell (it stays stored, with its samples)."""
        slot = int(slot)
        c = int(self.cell[slot])
        if c < 0:
            return
        members = self._cells[c]
        members.remove(slot)
        if not members:
            del self._cells[c]
        self.cell[slot] = -1

    def refile(self, slot: int) -> int | None:
        """Move a placed ``slot`` to the cell of its current mean if that changed (as
        :meth:`place`); returns the dropped slot or None."""
        c = int(self.cell_of([slot])[0])
        if c == int(self.cell[slot]):
            return None
        self.unplace(slot)
        return self.place(slot)

    def elites_sorted(self) -> dict[str, np.ndarray]:
        """Every cell's elite, by ascending cell (the repertoire); see
        :meth:`NoiseStrategy.elites_sorted`."""
        s = self.elite_slots()
        return {"index": self.occupied(), "solution": self.genome[s].copy(),
                "objective": self.fitness[s].copy(),
                "measures": self.mean(s) if s.size else np.zeros((0, 3)),
                "descriptor_std": self.std(s) if s.size else np.zeros((0, 3)),
                "n_evals": self.count[s].copy()}

    # ---------------------------------------------------------------------------- checkpoint
    def state(self) -> dict[str, np.ndarray]:
        """The placed genomes (in slot order) with their statistics; unplaced ones are never
        used again and are not saved. Slot order is preserved by :meth:`from_state`, so every
        ordering decision after a restore is the same."""
        s = np.flatnonzero(self.cell[:self._n] >= 0)
        return {"deep_genome": self.genome[s].copy(), "deep_fitness": self.fitness[s].copy(),
                "deep_dsum": self.dsum[s].copy(), "deep_dsq": self.dsq[s].copy(),
                "deep_count": self.count[s].copy(), "deep_cell": self.cell[s].copy()}

    @classmethod
    def from_state(cls, scenario: Scenario, depth: int,
                   arrays: dict[str, np.ndarray]) -> DeepArchive:
        """Rebuild from :meth:`state`; raises ValueError if the genomes do not re-file into the
        cells they were saved in (another scenario)."""
        arc = cls(scenario, depth=depth)
        g = np.asarray(arrays["deep_genome"], dtype=np.float64)
        slots = arc.new(g, np.asarray(arrays["deep_fitness"], dtype=np.float64))
        arc.dsum[slots] = arrays["deep_dsum"]
        arc.dsq[slots] = arrays["deep_dsq"]
        arc.count[slots] = arrays["deep_count"]
        saved = np.asarray(arrays["deep_cell"], dtype=np.int64)
        if slots.size:
            if np.any(arc.count[slots] < 1):
                raise ValueError("checkpoint deep archive has a genome without simulations")
            if not np.array_equal(arc.cell_of(slots), saved):
                raise ValueError("checkpoint deep archive does not re-file into the same cells; "
                                 "was it written under another scenario?")
        for s in slots:  # in slot order: each cell's order is rebuilt exactly
            if arc.place(int(s)) is not None:
                raise ValueError("checkpoint deep archive holds more genomes per cell than "
                                 f"--depth {depth}")
        return arc

