"""Fidelity: replay a bag through the workbench and compare with what the robot published.

:func:`fidelity` replays a bag's inputs through the deployed-mode node graph, each node on
the robot's own inputs, and compares every output with the message the robot published
(:class:`~workbench.fidelity.compare.Tolerance` states when two values are the same); each
difference gets a checked cause (:data:`CAUSES`).
"""

from .compare import Tolerance, compare_boxes, compare_clouds
from .replay import CAUSES, COMPARED, Difference, FidelityReport, NodeReport, fidelity

__all__ = ["CAUSES", "COMPARED", "Difference", "FidelityReport", "NodeReport", "Tolerance",
           "compare_boxes", "compare_clouds", "fidelity"]
