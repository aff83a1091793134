"""The gait NLP's row families (see :mod:`.base` for the bookkeeping).

Per phase, in this order: :class:`DefectRows` (per segment), then per node :class:`NodePathRows`,
:class:`ApproachImpulseRows`, :class:`PushReadyRows`, :class:`LockRows`; then :class:`KneeReleaseRows`,
:class:`EventRows`, :class:`ImpactAdmissibilityRows`, :class:`EventMapRows`. Then, once per
step: :class:`StartRows`, :class:`PeriodicityRows`, :class:`SpeedRows`.
"""

from biped.control.optimize.rows.base import Block, RowAssembler, RowBlock, RowFamily
from biped.control.optimize.rows.events import EventMapRows, EventRows, ImpactAdmissibilityRows
from biped.control.optimize.rows.locks import LockRows
from biped.control.optimize.rows.nodes import ApproachImpulseRows, KneeReleaseRows, NodePathRows, PushReadyRows
from biped.control.optimize.rows.segments import DefectRows, SegmentSpec, segment_rows
from biped.control.optimize.rows.step import PeriodicityRows, SpeedRows, StartRows

PHASE_FAMILIES = (DefectRows,)  # built first in each phase
NODE_FAMILIES = (NodePathRows, ApproachImpulseRows, PushReadyRows, LockRows)  # then at each node, in turn
END_FAMILIES = (KneeReleaseRows, EventRows, ImpactAdmissibilityRows, EventMapRows)  # then per phase
STEP_FAMILIES = (StartRows, PeriodicityRows, SpeedRows)  # once, after the phases

__all__ = ["Block", "RowAssembler", "RowBlock", "RowFamily", "DefectRows", "SegmentSpec", "segment_rows",
           "NodePathRows", "ApproachImpulseRows", "PushReadyRows", "LockRows", "KneeReleaseRows", "EventRows",
           "ImpactAdmissibilityRows", "EventMapRows", "StartRows", "PeriodicityRows", "SpeedRows",
           "PHASE_FAMILIES", "NODE_FAMILIES", "END_FAMILIES", "STEP_FAMILIES"]
