"""Emitters (ribs ask/tell) for evolving repertoires.

* :class:`PaperEmitter` (``--emitter paper``): the operator of Engebraaten et al. (2020),
  MODEL 7-8. Each offspring copies an elite chosen uniformly among the occupied cells
  (:meth:`~ribs.archives.GridArchive.sample_elites`, from the archive as it stood at the start of
  the generation) and adds a Gaussian step to exactly one gene, clipped to the genome bounds.
  Two gene choices:

  - ``uniform``: each of the 32 genes with probability 1/32, with that gene's sigma;
  - ``ffi2020``: the original's gene-index bug. It draws ``g`` uniformly in 0..31 (in the
    original's storage order k, c, s, t) and ``i = g mod 8``: ``g`` 0..7 mutates ``k_i``,
    9..15 ``c_i``, 25..31 ``s_i``, anything else (8, 16..24) ``t_i``. So ``c_1`` and ``s_1``
    (our genome indices 16 and 24) never mutate, ``t_1`` (index 8) is chosen with probability
    3/32 and every other gene with 1/32 (:data:`FFI2020_GENE_PROBABILITY`).

  With an empty archive :meth:`PaperEmitter.ask` returns the initial population: independent
  uniform genomes within the bounds.

* ``iso_line``: ribs' :class:`~ribs.emitters.IsoLineEmitter` (Vassiliades & Mouret 2018), with a
  per-gene isotropic sigma of 1 % of the gene's range and line sigma 0.2.
* ``cma_me``: ribs' :class:`~ribs.emitters.EvolutionStrategyEmitter` with CMA-ES and the
  two-stage improvement ranker (Fontaine et al. 2020), several emitters sharing the batch.
  CMA-ES runs in the unit cube (:class:`UnitCubeCMAES`) because the genes' ranges differ by
  three orders of magnitude (t: 1, c: 1000).

All randomness comes from explicitly seeded numpy Generators whose states are checkpointed
(:func:`emitter_state` / :func:`restore_emitter_state`).
"""

from __future__ import annotations

import base64
import pickle
from typing import Any

import numpy as np
from ribs.emitters import EmitterBase, EvolutionStrategyEmitter, IsoLineEmitter
from ribs.emitters.opt import CMAEvolutionStrategy, EvolutionStrategyBase

from mfbase.scenario import Scenario
from onboard.controller import GENOME_LENGTH

EMITTERS = ("paper", "iso_line", "cma_me")
MUTATIONS = ("ffi2020", "uniform")
_BLOCKS = ("k", "t", "c", "sigma")  # genome layout: k[0:8], t[8:16], c[16:24], sigma[24:32]


def _ffi2020_gene_map() -> np.ndarray:
    """(32,) int64: our genome index mutated when the original draws ``g`` (MODEL 7)."""
    out = np.empty(GENOME_LENGTH, dtype=np.int64)
    for g in range(GENOME_LENGTH):
        i = g % 8
        if g <= 7:
            out[g] = i  # k_i
        elif 9 <= g <= 15:
            out[g] = 16 + i  # c_i
        elif 25 <= g <= 31:
            out[g] = 24 + i  # s_i
        else:  # g = 8, 16..24 fall through to the scale branch
            out[g] = 8 + i  # t_i
    return out


#: ``FFI2020_GENE_MAP[g]``: genome index mutated for the original's draw ``g`` in 0..31.
FFI2020_GENE_MAP = _ffi2020_gene_map()
#: (32,) probability that the ``ffi2020`` operator mutates each genome index.
FFI2020_GENE_PROBABILITY = np.bincount(FFI2020_GENE_MAP, minlength=GENOME_LENGTH) / GENOME_LENGTH


def gene_sigmas(sigma: dict[str, float]) -> np.ndarray:
    """(32,) float64 per-gene mutation std in genome order from ``{k, t, c, sigma}``."""
    return np.concatenate([np.full(8, float(sigma[b])) for b in _BLOCKS])


#: ``iso_line``'s parameters (ribs' Iso+LineDD, Vassiliades & Mouret 2018): the isotropic std as
#: a share of each gene's range, and the std of the step along the line between two elites.
ISO_SIGMA_SHARE = 0.01
LINE_SIGMA = 0.2


def iso_line(parents: np.ndarray, others: np.ndarray, rng: np.random.Generator,
             lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Iso+LineDD offspring of ``parents`` towards ``others``, clipped to [lo, hi], drawn by
    ribs' :class:`~ribs.emitters.operators.IsoLineOperator` (the operator of ``--emitter
    iso_line``) with a seed taken from ``rng``, so that ``rng``'s state alone fixes the result
    (what the robust strategies checkpoint).

    Args:
        parents, others: (B, 32) float64 elites (not modified); rng: draws one seed.
        lo, hi: (32,) bounds.
    Returns:
        (B, 32) float64 offspring.
    """
    from ribs.emitters.operators import IsoLineOperator

    op = IsoLineOperator(iso_sigma=ISO_SIGMA_SHARE * (hi - lo), line_sigma=LINE_SIGMA,
                         seed=int(rng.integers(0, 2**63 - 1)))
    out = op.ask(np.stack([np.asarray(parents, dtype=np.float64),
                           np.asarray(others, dtype=np.float64)]))
    return np.clip(out, lo, hi)


def uniform_genomes(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray,
                    n: int) -> np.ndarray:
    """(n, 32) float64 genomes with independent uniform genes in [lo, hi] (MODEL 7)."""
    return lo + rng.random((n, lo.shape[0])) * (hi - lo)


def mutate(parents: np.ndarray, rng: np.random.Generator, mutation: str, sigmas: np.ndarray,
           lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mutate exactly one gene of each parent by a Gaussian step, clipped to [lo, hi].

    Args:
        parents: (B, 32) float64 (not modified).
        rng: draws B gene choices, then B standard normals.
        mutation: ``ffi2020`` or ``uniform`` (see the module docstring).
        sigmas: (32,) per-gene std; lo, hi: (32,) bounds.
    Returns:
        (offspring (B, 32) float64, mutated gene index (B,) int64).
    """
    b = parents.shape[0]
    g = rng.integers(0, GENOME_LENGTH, size=b)
    if mutation == "ffi2020":
        gene = FFI2020_GENE_MAP[g]
    elif mutation == "uniform":
        gene = g.astype(np.int64)
    else:
        raise ValueError(f"mutation must be one of {', '.join(MUTATIONS)}, got {mutation!r}")
    step = rng.standard_normal(b) * sigmas[gene]
    out = np.array(parents, dtype=np.float64, copy=True)
    rows = np.arange(b)
    out[rows, gene] = np.clip(out[rows, gene] + step, lo[gene], hi[gene])
    return out, gene


class PaperEmitter(EmitterBase):
    """The paper's MAP-Elites operator as a ribs emitter (module docstring).

    Args:
        archive: the archive parents are sampled from (``sample_elites``).
        lower_bounds, upper_bounds: (32,) genome bounds.
        sigmas: (32,) per-gene mutation std (:func:`gene_sigmas`).
        mutation: ``ffi2020`` or ``uniform``.
        batch_size: offspring per :meth:`ask` once the archive has elites.
        init_size: genomes returned by :meth:`ask` while the archive is empty.
        seed: seed of the emitter's generator (gene choices, steps, initial genomes).
    """

    def __init__(self, archive: Any, *, lower_bounds: np.ndarray, upper_bounds: np.ndarray,
                 sigmas: np.ndarray, mutation: str = "uniform", batch_size: int = 200,
                 init_size: int = 200, seed: int | np.random.SeedSequence | None = None) -> None:
        super().__init__(archive, solution_dim=archive.solution_dim, bounds=None,
                         lower_bounds=lower_bounds, upper_bounds=upper_bounds)
        if mutation not in MUTATIONS:
            raise ValueError(f"mutation must be one of {', '.join(MUTATIONS)}, got {mutation!r}")
        self._sigmas = np.asarray(sigmas, dtype=np.float64)
        self._mutation = mutation
        self._batch_size = int(batch_size)
        self._init_size = int(init_size)
        self.rng = np.random.default_rng(seed)

    @property
    def batch_size(self) -> int:
        """Offspring per generation."""
        return self._batch_size

    def ask(self) -> np.ndarray:
        """(init_size, 32) uniform genomes if the archive is empty, else (batch_size, 32)
        offspring, one per uniformly sampled elite, each mutated in one gene."""
        if self.archive.empty:
            return uniform_genomes(self.rng, self.lower_bounds, self.upper_bounds,
                                   self._init_size)
        parents = self.archive.sample_elites(self._batch_size)["solution"]
        out, _ = mutate(parents, self.rng, self._mutation, self._sigmas, self.lower_bounds,
                        self.upper_bounds)
        return out


class UnitCubeCMAES(EvolutionStrategyBase):
    """ribs' CMA-ES run in the unit cube and mapped affinely onto finite box bounds.

    The genes' ranges differ by orders of magnitude (t: 1, c: 1000) while CMA-ES starts with one
    isotropic step size, so it searches ``u`` in [0, 1]^n and proposes ``lo + u (hi - lo)``.
    Same constructor as every ribs ES (``sigma0`` is relative to the ranges).
    """

    def __init__(self, sigma0: float, solution_dim: int, batch_size: int | None = None,
                 seed: Any = None, dtype: Any = np.float64,
                 lower_bounds: Any = -np.inf, upper_bounds: Any = np.inf) -> None:
        lo = np.broadcast_to(np.asarray(lower_bounds, dtype=np.float64), (solution_dim,))
        hi = np.broadcast_to(np.asarray(upper_bounds, dtype=np.float64), (solution_dim,))
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("UnitCubeCMAES needs finite bounds")
        self._lo = lo.copy()
        self._hi = hi.copy()
        self._scale = hi - lo
        self._inner = CMAEvolutionStrategy(sigma0, solution_dim, batch_size, seed, dtype,
                                           0.0, 1.0)
        self.batch_size = self._inner.batch_size
        self.solution_dim = solution_dim

    def reset(self, x0: np.ndarray) -> None:
        self._inner.reset(np.clip((np.asarray(x0) - self._lo) / self._scale, 0.0, 1.0))

    def check_stop(self, ranking_values: np.ndarray) -> bool:
        return self._inner.check_stop(ranking_values)

    def ask(self, batch_size: int | None = None) -> np.ndarray:
        u = self._inner.ask(batch_size)
        return np.clip(self._lo + u * self._scale, self._lo, self._hi)

    def tell(self, ranking_indices: np.ndarray, ranking_values: np.ndarray,
             num_parents: int) -> None:
        self._inner.tell(ranking_indices, ranking_values, num_parents)


def _split(total: int, parts: int) -> list[int]:
    base, extra = divmod(total, parts)
    return [base + (1 if i < extra else 0) for i in range(parts)]


def make_emitters(kind: str, archive: Any, scenario: Scenario, *, mutation: str, batch: int,
                  init: int, seed: int) -> list[EmitterBase]:
    """The emitters for ``--emitter kind``; their batch sizes sum to ``batch``.

    Args:
        kind: ``paper``, ``iso_line`` or ``cma_me``.
        archive: the run's archive.
        scenario: genome bounds and mutation sigmas.
        mutation: ``ffi2020`` or ``uniform`` (``paper`` only).
        batch: offspring per generation; init: size of the initial population.
        seed: emitter seed (each emitter gets its own child of ``SeedSequence(seed)``).
    """
    lo, hi = scenario.bounds_arrays()
    if kind == "paper":
        return [PaperEmitter(archive, lower_bounds=lo, upper_bounds=hi,
                             sigmas=gene_sigmas(scenario.evolution.mutation_sigma),
                             mutation=mutation, batch_size=batch, init_size=init,
                             seed=np.random.SeedSequence(seed))]
    if kind == "iso_line":
        return [IsoLineEmitter(archive, iso_sigma=ISO_SIGMA_SHARE * (hi - lo),
                               line_sigma=LINE_SIGMA, x0=(lo + hi) / 2, lower_bounds=lo,
                               upper_bounds=hi, batch_size=batch,
                               seed=int(np.random.SeedSequence(seed).generate_state(1)[0]))]
    if kind == "cma_me":
        n = max(1, min(5, batch // 8))
        children = np.random.SeedSequence(seed).spawn(n)
        return [EvolutionStrategyEmitter(archive, x0=(lo + hi) / 2, sigma0=0.2,
                                         ranker="2imp", es=UnitCubeCMAES,
                                         selection_rule="filter", restart_rule="no_improvement",
                                         lower_bounds=lo, upper_bounds=hi, batch_size=size,
                                         seed=child)
                for size, child in zip(_split(batch, n), children, strict=True)]
    raise ValueError(f"emitter must be one of {', '.join(EMITTERS)}, got {kind!r}")


# ------------------------------------------------------------------------------ checkpoints
def emitter_state(emitters: list[EmitterBase]) -> dict[str, Any]:
    """JSON-able state of the emitters, enough to continue exactly.

    ``PaperEmitter`` and ``IsoLineEmitter`` hold nothing but a numpy Generator, stored as its
    ``bit_generator.state``. CMA-ME emitters (mean, covariance, paths, ranker, restarts) are
    pickled with their archive reference detached, base64-encoded, and tagged with the ribs and
    numpy versions; :func:`restore_emitter_state` refuses another version.
    """
    import ribs

    out: list[dict[str, Any]] = []
    for em in emitters:
        if isinstance(em, PaperEmitter):
            out.append({"kind": "paper", "rng": em.rng.bit_generator.state})
        elif isinstance(em, IsoLineEmitter):
            out.append({"kind": "iso_line", "rng": em._rng.bit_generator.state})
        else:
            arc = em._archive
            try:
                em._archive = None
                blob = pickle.dumps(em, protocol=pickle.HIGHEST_PROTOCOL)
            finally:
                em._archive = arc
            out.append({"kind": "pickle", "pickle": base64.b64encode(blob).decode("ascii"),
                        "ribs": ribs.__version__, "numpy": np.__version__})
    return {"emitters": out}


def restore_emitter_state(emitters: list[EmitterBase], state: dict[str, Any],
                          archive: Any) -> list[EmitterBase]:
    """Put :func:`emitter_state` back into freshly made ``emitters``; returns the emitters to
    use (pickled ones are replaced by their unpickled copies attached to ``archive``).

    Raises:
        ValueError: the state does not fit the emitters, or was pickled by another ribs/numpy.
    """
    import ribs

    saved = state["emitters"]
    if len(saved) != len(emitters):
        raise ValueError(f"checkpoint has {len(saved)} emitters, this run {len(emitters)}")
    out: list[EmitterBase] = []
    for em, st in zip(emitters, saved, strict=True):
        if st["kind"] == "paper" and isinstance(em, PaperEmitter):
            em.rng.bit_generator.state = st["rng"]
            out.append(em)
        elif st["kind"] == "iso_line" and isinstance(em, IsoLineEmitter):
            em._rng.bit_generator.state = st["rng"]
            out.append(em)
        elif st["kind"] == "pickle":
            if st["ribs"] != ribs.__version__ or st["numpy"] != np.__version__:
                raise ValueError(f"checkpoint emitters were saved with ribs {st['ribs']} / "
                                 f"numpy {st['numpy']}, this is ribs {ribs.__version__} / "
                                 f"numpy {np.__version__}")
            new = pickle.loads(base64.b64decode(st["pickle"]))  # noqa: S301 - own checkpoint
            new._archive = archive
            out.append(new)
        else:
            raise ValueError(f"checkpoint emitter kind {st['kind']!r} does not match "
                             f"{type(em).__name__}")
    return out
