"""mfswarm's world: scenarios, dynamics, RF, descriptors, the batch simulator and the MAVLink
vehicle simulator.

Stable API::

    from sim import Scenario, evaluate
    scn = Scenario.load("frontiers2020")
    ev = evaluate(genomes, scn, evals=5, seed=1)
"""

from sim.descriptors import fitness
from sim.evaluate import Evaluation, evaluate
from sim.scenario import Scenario, ScenarioError

__all__ = ["Evaluation", "Scenario", "ScenarioError", "evaluate", "fitness"]
