"""qp-bimanual: shared-control bimanual manipulation with a constrained-QP differential IK.

Data flow of one control tick (each stage in one module):
hand input (:mod:`qp_bimanual.input`) → retargeting (:mod:`qp_bimanual.retargeting`) →
features / classifier / assistance policy (later issues) → task set
(:mod:`qp_bimanual.tasks`) → IK backend (:mod:`qp_bimanual.backends`) → safe command
(:mod:`qp_bimanual.controller`) → viewer / recorder.
"""

__version__ = "0.1.0"
