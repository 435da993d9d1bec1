"""mfswarm's world: scenarios, dynamics, RF, descriptors, the batch simulator and the MAVLink
vehicle simulator.

Stable API::

    from sim import Scenario, evaluate
    scn = Scenario.load("frontiers2020")
    ev = evaluate(genomes, scn, evals=5, seed=1)

The scenario schema lives in the base layer (:mod:`mfbase.scenario`); it is re-exported here
because ``from sim import Scenario`` is part of the stable API.
"""

from mfbase.scenario import Scenario, ScenarioError
from sim.descriptors import fitness
from sim.evaluate import Evaluation, evaluate

__all__ = ["Evaluation", "Scenario", "ScenarioError", "evaluate", "fitness"]
