"""Attachment pose generator, eq. (5): phantom points climb a capability measure.

Each phantom i has an arc-length position ``s_i`` on the convex hull boundary (body frame)
and a thrust angle ``theta_i``. One iteration of the sampled-data version of (5):

- ``G = grad`` of the measure (V, or the task compatibility alpha) w.r.t. (x_i, y_i, theta_i);
- ``D = max(G_xy . s+, G_xy . s-)``; the phantom moves along the better tangent with speed
  D only if D > 0 (NOTES P8); a step never passes a corner: it stops on it (an arc length
  within 1e-7 m of a vertex is snapped onto it);
- ``theta_i`` follows dV/dtheta_i and is projected onto the achievable set: within a cone
  around the inward normal of the face it sits on; on a corner the union of both faces'
  cones (NOTES P9);
- the step size h is chosen by backtracking (halve on a decrease, x1.5 after a success) so
  the measure never decreases (NOTES P6). A climb ends when backtracking fails, the
  gradient vanishes, 10 consecutive steps each gain less than ``tolerance`` (relative), or
  100 steps together gain less than 0.01 % (a zigzag creeping along a ridge). On a hull
  more than 20 m round the arc-length part of a step is scaled by perimeter / 20 m
  (:func:`controllers.attachment.climb.arc_step_scale`, issue 12): the gradient per metre
  falls with the hull's size, and without the factor the climb on a 60 m x 40 m barge sat
  at the step cap until its iteration limit; smaller hulls climb as before.

The climb runs on the logarithm of the measure: the same gradient directions and the same
maximiser as V itself, but scale-free (V of the paper case is ~1e-8), so one step-size rule
works for any mass, inertia or vessel count.

Turning a corner (NOTES P8, P9), ``corner_rule``:

- ``"transfer"`` (default, our reading of P8/P9). On a corner either face's cone may
  serve, so the feasible thrust angles there are the union of the two cones and theta
  climbs inside that union. A phantom on a corner whose D points onto face F, with a
  theta outside F's cone, is evaluated both ways in each trial step: holding on the corner
  (theta keeps climbing in the union, possibly into F's cone) and stepping onto F with the
  theta it needs there (projected into F's cone); the better is the trial, accepted if V
  does not decrease. When ordinary steps stall (3 small gains, and again before the climb
  may stop), *corner transfers* are tried: every phantom on a corner whose theta lies
  outside one face's cone is stepped onto that face with theta projected into the face's
  cone, by 1, 1/2, ..., 1/32 of the face's length (never past its far corner), whatever
  its D says with its current theta; the best transfer that raises V and keeps sigma is
  taken and the climb resumes. Every accepted state is feasible and V never decreases
  (P6); the climb stops only when neither an ordinary step nor a transfer raises V.
- ``"strict"`` (the generator's behaviour before this rule): the step onto the next face
  projects theta into that face's cone inside the joint step; when that projection lowers
  V backtracking rejects the whole step, so phantoms end stuck on corners. Kept to
  compare (paper case: V 3.0e-12 -> 2.59e-9, all four phantoms on the +x face; the
  transfer rule turns the corners and moves phantoms along the two horizontal edges, as
  the paper's text says its phantoms did: 5.38e-9).

Minimum separation sigma (NOTES P10): a pair of phantoms at least sigma apart may never
come closer than sigma; a pair that starts closer (the paper's start has phantoms
centimetres apart) may only separate. A step that would break this is first shortened to
where the offending pair reaches sigma (within one step every path is a straight segment);
a move that still breaks it is undone for both phantoms of the pair (as before). If the
climb still ends with a pair closer than sigma, two feasible restarts are climbed with the
constraint active from the first step: the start spread along the boundary until every pair
is sigma apart, and the end state spread likewise; the higher is returned. The reported
history is that of the final climb, so it is monotone either way.

The separation rule looks only at the pairs that can be closer than sigma, found by a sort
along the boundary (:mod:`controllers.attachment.pairs`; the same pairs and numbers as all
n^2, so the same climb). The climb is vectorised over phantoms and over starts: one numpy
pass climbs a stack of starts, each row with its own step size and termination;
:func:`generate_attachment_poses` is a stack of one, :func:`generate_attachment_poses_many`
climbs many. The climb finds a
local optimum (NOTES, after P10); :func:`generate_attachment_poses_global` (issue 5) climbs
from the paper start plus stratified starts, refines the best with coordinate sweeps and
keeps the best.

Departures from the generator as it was, besides the corner rule: CW from vertex 0 a
phantom now reaches the last vertex (``ConvexHull.distance_to_corner_m`` returns 0 there,
which froze such a phantom's arc position); an arc length within 1e-7 m below a vertex
now counts as on it for its tangents and faces too (it took the previous edge's).
"""

from controllers.attachment.boundary import (
    DEFAULT_ACHIEVABLE_CONE_RAD,
    achievable_thrust_angle,
    thrust_angle_is_achievable,
)
from controllers.attachment.climb import attachment_gradient_step
from controllers.attachment.generator import (
    CORNER_RULES,
    generate_attachment_poses,
    generate_attachment_poses_many,
)
from controllers.attachment.global_search import generate_attachment_poses_global
from controllers.attachment.measure import CapabilityMeasure
from controllers.attachment.phantoms import (
    attachment_starts,
    initial_phantoms,
    min_pairwise_distance_m,
    pairwise_distances_m,
    poses_from_phantoms,
    spread_phantoms,
)
from controllers.attachment.results import AttachmentResult

__all__ = [
    "CORNER_RULES",
    "DEFAULT_ACHIEVABLE_CONE_RAD",
    "AttachmentResult",
    "CapabilityMeasure",
    "achievable_thrust_angle",
    "attachment_gradient_step",
    "attachment_starts",
    "generate_attachment_poses",
    "generate_attachment_poses_global",
    "generate_attachment_poses_many",
    "initial_phantoms",
    "min_pairwise_distance_m",
    "pairwise_distances_m",
    "poses_from_phantoms",
    "spread_phantoms",
    "thrust_angle_is_achievable",
]
