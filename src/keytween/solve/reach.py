"""The reach stage (reach): every keyed frame posed alone by damped Gauss-Newton over its root and joint
rotations (reach_pose), the body led to where those poses stand, and each pose's change spread over the
frames around its key (refinement.falloff_weights). Its guarantee: every key the bones can meet is met at
its frame to within ReachConfig.tolerance, and a motion that meets its keys already is left as it is
(tests/test_solve_stages.py)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import torch

from keytween.corrections import correct_path, falloff_weights
from keytween.geometry import across_vectors, across_weights, body_headings, heading_change, heading_vectors
from keytween.rotations import rigid_points_registration, rotmat_to_rotvec, rotvec_to_rotmat
from keytween.skeleton import CHILDREN, NUM_JOINTS, PARENTS, forward_kinematics, inverse_kinematics, world_rotations
from keytween.solve.smoothing import smooth_through
from keytween.solve.stages import SolveState


@dataclass(frozen=True)
class ReachConfig:
    """Settings of the reach stage (and of reach_pose)."""

    falloff: float = 0.5  # seconds around a keyframe over which the body reaches it
    iterations: int = 30  # damped Gauss-Newton iterations per keyframe frame
    # How much a joint's rotation (or the root's translation, per metre) costs: the limbs bend first, the
    # spine and the whole body less, so a hand target is reached with the arm and a bend.
    root_translation_cost: float = 8.0
    # Raising (or lowering) the root costs this many times more than moving it across: a person reaches up
    # with the arm and the back before they rise on their toes. At 1x the shipped wave example (a wrist
    # keyed at 1.75 m) lifted the whole body, both feet 2-9 cm off the floor on 5-10 % of its frames; at 10x
    # on 0-1 % (the keys met exactly either way: they are hard).
    root_rise_factor: float = 10.0
    # (joint, cost) of the joints whose rotation costs other than 1: the pelvis, the spine, the neck, collars.
    joint_cost: tuple[tuple[int, float], ...] = ((0, 6.0), (3, 3.0), (6, 3.0), (9, 3.0), (12, 3.0), (15, 3.0),
                                                 (13, 2.0), (14, 2.0))  # fmt: skip
    tolerance: float = 1e-5  # m: a keyframe is met when its joints are this close to their targets
    max_dropped: int = 4  # how many unreachable entries of one pose reach_pose leaves out, one at a time
    lead_smoothing: float = 400.0  # Whittaker weight of the root's lead towards keys of other joints


def reach(state: SolveState, config: ReachConfig) -> SolveState:
    """The state with its motion bent towards its keyframes (reach_keyframes)."""
    rotations, root = reach_keyframes(
        state.rotations, state.root, state.offsets, state.targets, state.pinned, state.fps, config,
        state.facing, state.facing_keyed, getattr(state.plan, "poses", ()),
    )  # fmt: skip
    return replace(state, rotations=rotations, root=root)


def _descendants() -> torch.Tensor:
    """(22, 22) bool: [k, j] when joint k lies below joint j (k != j)."""
    below = torch.zeros(NUM_JOINTS, NUM_JOINTS, dtype=torch.bool)
    for k in range(NUM_JOINTS):
        a = PARENTS[k]
        while a >= 0:
            below[k, a] = True
            a = PARENTS[a]
    return below


_BELOW = _descendants()
# The hips-and-shoulders across vector as a sum over joints (keytween.geometry's heading rule).
_ACROSS = torch.as_tensor(across_weights())
# Joints whose rotation moves some other joint (leaves move nothing).
_MOVERS = [j for j in range(NUM_JOINTS) if CHILDREN[j]]


def _skew(v: torch.Tensor) -> torch.Tensor:
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = torch.zeros_like(x)
    return torch.stack(
        [torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1), torch.stack([-y, x, zero], -1)], -2
    )


def reach_pose(
    rotations: torch.Tensor,
    root: torch.Tensor,
    offsets: torch.Tensor,
    targets: torch.Tensor,
    importance: torch.Tensor,
    iterations: int = 30,
    facing: torch.Tensor | None = None,
    facing_importance: torch.Tensor | None = None,
    config: ReachConfig = ReachConfig(),
    witness: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Poses (n, 22, 3, 3) local rotations and (n, 3) roots changed as little as possible (in the costs of
    config.root_translation_cost / joint_cost) so that FK meets targets (n, 22, 3) wherever importance (n, 22) is
    above 0, and faces the forward directions facing (n, 3) (unit, in the ground plane) wherever
    facing_importance (n,) is. Entries of importance 1 are hard: after a first solve that trades every target
    off by its importance, a second one from there meets the hard ones alone, exactly. Where they still
    miss, the entry missed most is out of reach: it is left out and the others are met from the pose that
    went as far as it could towards all of them (repeated for up to config.max_dropped entries). witness
    (rotations (n, 22, 3, 3), roots (n, 3), which (n,) bool): a pose known to meet the hard targets (the keys
    stage's, KeyPlan.poses), the last start of a pose that still misses."""
    # One piece: the soft solve, the hard solve and dropping the worst miss share the poses and masks they refine.
    n = rotations.shape[0]
    if facing is None or facing_importance is None:
        facing = torch.zeros(n, 3, dtype=torch.float64)
        facing_importance = torch.zeros(n, dtype=torch.float64)
    # The facing is a 23rd entry of each pose's targets: its "distance" is _facing_miss's (metres).
    importance = torch.cat([importance.to(torch.float64), facing_importance.to(torch.float64)[:, None]], dim=1)
    if n == 0 or not bool((importance > 0).any()):
        return rotations, root

    def run(rot, rt, chosen, weight, steps):
        return _gauss_newton(
            rot, rt, offsets, targets[chosen], weight[:, :-1], steps, facing[chosen], weight[:, -1], config
        )

    def misses(rot, rt, chosen):
        joints = forward_kinematics(rot, rt, offsets)
        return torch.cat(
            [(targets[chosen] - joints).norm(dim=-1), _facing_miss(joints, facing[chosen])[:, None]], dim=1
        )

    everyone = torch.arange(n)
    hard = (importance >= 1).to(torch.float64)
    if bool(((importance > 0) & (importance < 1)).any()):
        # A compromise never converges to zero: a few steps give the hard pass its starting pose.
        rotations, root = run(rotations, root, everyone, importance, max(1, iterations // 3))
    reached_rotations, reached_root = run(rotations, root, everyone, hard, iterations)
    distance = misses(reached_rotations, reached_root, everyone)
    if witness is not None:
        # A pose known to meet the keys, facing included (KeyPlan.poses): the start that does where this
        # pose's own start leads elsewhere, tried before the facing is given up.
        stuck = torch.nonzero(((distance > config.tolerance) & (hard > 0)).any(-1) & witness[2]).flatten()
        if len(stuck):
            again_rotations, again_root = run(witness[0][stuck], witness[1][stuck], stuck, hard[stuck], iterations)
            score = (misses(again_rotations, again_root, stuck) * hard[stuck]).sum(-1)
            better = score < (distance[stuck] * hard[stuck]).sum(-1)
            reached_rotations[stuck[better]], reached_root[stuck[better]] = again_rotations[better], again_root[better]
            distance = misses(reached_rotations, reached_root, everyone)
    # A pose that misses with a facing to meet leaves the facing out first: the joints a keyframe pins say
    # more than the heading it asks for.
    unfaced = torch.nonzero(((distance > config.tolerance) & (hard > 0)).any(-1) & (hard[:, -1] > 0)).flatten()
    if len(unfaced):
        hard = hard.clone()
        hard[unfaced, -1] = 0.0
        reached_rotations[unfaced], reached_root[unfaced] = run(
            reached_rotations[unfaced], reached_root[unfaced], unfaced, hard[unfaced], iterations
        )
        distance = misses(reached_rotations, reached_root, everyone)
    # A pose that still misses may sit in a local minimum: start it again from elsewhere (the whole body
    # moved, then the pelvis turned alone) and keep whichever start meets more. All starts of all stuck
    # poses run as one batch: the solve is cheap per pose and dear per call.
    for restarts in (_whole_body_restarts, _pelvis_restarts):
        stuck = torch.nonzero(((distance > config.tolerance) & (hard > 0)).any(-1)).flatten()
        if not len(stuck):
            break
        starts = restarts(reached_rotations[stuck], reached_root[stuck], offsets, targets[stuck], hard[stuck, :-1])
        chosen = stuck.repeat(len(starts))
        again_rotations, again_root = run(
            torch.cat([r for r, _ in starts]), torch.cat([t for _, t in starts]), chosen, hard[chosen], iterations
        )
        score = (misses(again_rotations, again_root, chosen) * hard[chosen]).sum(-1).reshape(len(starts), len(stuck))
        score = torch.cat([(distance[stuck] * hard[stuck]).sum(-1)[None], score])
        choice = score.argmin(0)  # 0: the pose as it was
        better = torch.nonzero(choice > 0).flatten()
        pick = (choice[better] - 1) * len(stuck) + better
        reached_rotations[stuck[better]] = again_rotations[pick]
        reached_root[stuck[better]] = again_root[pick]
        distance = misses(reached_rotations, reached_root, everyone)
    met_rotations, met_root, weight = reached_rotations, reached_root, hard
    for _ in range(config.max_dropped):
        distance = misses(met_rotations, met_root, everyone)
        missing = ((distance > config.tolerance) & (weight > 0)).any(-1)
        if not missing.any():
            break
        # The entry missed the most in each pose that misses is the one out of reach: leave it out and
        # meet the others from the pose that went as far as it could towards every target.
        worst = torch.where(weight > 0, distance, -1.0).argmax(-1)
        weight = weight.clone()
        weight[torch.nonzero(missing).flatten(), worst[missing]] = 0.0
        met_rotations, met_root = run(reached_rotations, reached_root, everyone, weight, iterations)
    return met_rotations, met_root


def _facing_residual(joints: torch.Tensor, facing: torch.Tensor) -> torch.Tensor:
    """(n,) how far (metres) the hips-and-shoulders across vector of poses (n, 22, 3) leans towards the
    target forward directions facing (n, 3): 0 when the body faces that way (or exactly away from it)."""
    return (across_vectors(joints) * facing).sum(-1)


def _facing_miss(joints: torch.Tensor, facing: torch.Tensor) -> torch.Tensor:
    """(n,) how far (metres) poses (n, 22, 3) are from facing the forward directions facing (n, 3): the
    residual the solve drives to 0 where the body faces that way, the across vector's length added where it
    faces away (where that residual is 0 too), so a pose turned the wrong way round counts as a miss."""
    across = across_vectors(joints)
    away = (across[..., 2] * facing[..., 0] - across[..., 0] * facing[..., 2]) < 0  # forward = up x across
    return (across * facing).sum(-1).abs() + torch.where(away, across.norm(dim=-1), torch.zeros_like(across[..., 0]))


def _gauss_newton(
    rotations, root, offsets, targets, weight, iterations: int, facing=None, facing_weight=None, config=ReachConfig()
):
    """Damped Gauss-Newton (Levenberg-Marquardt) on the root translation and a rotation vector per joint,
    minimising the weighted squared distances of FK's joints to targets plus the cost-weighted change;
    each pose stops once it has converged (the others go on). facing (n, 3) and facing_weight (n,): target
    forward directions in the ground plane, met by the body's hips-and-shoulders rule (features)."""
    n = rotations.shape[0]
    if facing is None:
        facing = torch.zeros(n, 3, dtype=torch.float64)
        facing_weight = torch.zeros(n, dtype=torch.float64)
    cost = torch.ones(3 + 3 * len(_MOVERS), dtype=torch.float64)
    cost[:3] = config.root_translation_cost
    cost[1] = config.root_translation_cost * config.root_rise_factor
    joint_cost = dict(config.joint_cost)
    for i, j in enumerate(_MOVERS):
        cost[3 + 3 * i : 6 + 3 * i] = joint_cost.get(j, 1.0)
    scale = cost.rsqrt()
    all_rows = torch.cat([weight.repeat_interleave(3, dim=1), facing_weight[:, None]], dim=1)  # (n, 67)

    def residuals(joints, chosen):
        return (
            torch.cat(
                [
                    (targets[chosen] - joints).reshape(len(joints), -1),
                    -_facing_residual(joints, facing[chosen])[:, None],
                ],
                dim=1,
            )
            * all_rows[chosen]
        )

    damping = torch.full((n,), 1e-3, dtype=torch.float64)
    rotations, root = rotations.clone(), root.clone()
    joints = forward_kinematics(rotations, root, offsets)
    everyone = torch.arange(n)
    error = residuals(joints, everyone).square().sum(-1)
    for _ in range(iterations):
        active = torch.nonzero(error >= (1e-2 * config.tolerance) ** 2).flatten()
        if len(active) == 0:
            break
        m = len(active)
        rot, rt, pos, rows = rotations[active], root[active], joints[active], all_rows[active]
        residual = residuals(pos, active)
        world = torch.stack(world_rotations(rot), dim=1)  # (m, 22, 3, 3)
        jacobian = torch.zeros(m, NUM_JOINTS, 3, 3 + 3 * len(_MOVERS), dtype=torch.float64)
        jacobian[:, :, :, :3] = torch.eye(3, dtype=torch.float64)
        for i, j in enumerate(_MOVERS):
            # d joint_k / d rotation vector of joint j: -[p_k - p_j]x G_j for k below j (0 elsewhere).
            block = -_skew(pos - pos[:, j : j + 1]) @ world[:, j : j + 1]  # (m, 22, 3, 3)
            jacobian[:, :, :, 3 + 3 * i : 6 + 3 * i] = block * _BELOW[:, j, None, None].to(block)
        # The facing row: d (across . facing) = facing . sum_k c_k d joint_k.
        facing_row = torch.einsum("k,mkcp,mc->mp", _ACROSS.to(jacobian), jacobian, facing[active])
        stacked = torch.cat([jacobian.reshape(m, NUM_JOINTS * 3, -1), facing_row[:, None]], dim=1)
        scaled = stacked * rows[..., None] * scale
        normal = scaled.transpose(-1, -2) @ scaled
        system = normal + damping[active, None, None] * torch.eye(normal.shape[-1], dtype=torch.float64)
        step = torch.linalg.solve(system, (scaled.transpose(-1, -2) @ residual[..., None]))[..., 0] * scale
        step = step.clamp(-0.5, 0.5)
        trial_root = rt + step[:, :3]
        trial = rot.clone()
        trial[:, _MOVERS] = rot[:, _MOVERS] @ rotvec_to_rotmat(step[:, 3:].reshape(m, len(_MOVERS), 3))
        trial_joints = forward_kinematics(trial, trial_root, offsets)
        trial_error = residuals(trial_joints, active).square().sum(-1)
        better = trial_error < error[active]
        keep = active[better]
        rotations[keep], root[keep], joints[keep] = trial[better], trial_root[better], trial_joints[better]
        error[keep] = trial_error[better]
        damping[active] = torch.where(better, damping[active] * 0.3, damping[active] * 10).clamp(1e-12, 1e8)
    return rotations, root


# Turns (rotation vectors, radians) of the pelvis from which reach_pose starts a pose again that missed.
RESTART_TURNS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0),
    (0.0, 0.0, -1.0), (0.0, 3.1, 0.0),
)  # fmt: skip


def _whole_body_restarts(rotations, root, offsets, targets, pinned) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Starting poses (rotations (m, 22, 3, 3), roots (m, 3)) for poses that missed their pinned targets
    (m, 22, 3) (pinned (m, 22) > 0), the whole body moved: the inverse kinematics of their joints with the
    pinned ones moved onto their targets, turned about the pelvis by each of RESTART_TURNS (pins that
    leave the pelvis one degree of freedom can hold a near-solution on the wrong side of it); then the
    pose that missed and the rest pose, each moved as one rigid body onto the pinned targets (Kabsch:
    rigid_points_registration; with fewer than three pinned joints, moved only)."""
    missed = forward_kinematics(rotations, root, offsets)
    start_rotations, start_root = inverse_kinematics(torch.where(pinned[..., None] > 0, targets, missed), offsets)
    starts = []
    for turn in RESTART_TURNS:
        turned = start_rotations.clone()
        turned[:, 0] = rotvec_to_rotmat(torch.tensor(turn, dtype=torch.float64)) @ turned[:, 0]
        starts.append((turned, start_root))
    rest = torch.eye(3, dtype=torch.float64).expand_as(rotations)
    enough = ((pinned > 0).sum(-1) >= 3)[:, None]
    rest_root = torch.zeros_like(root)
    for pose, pelvis, joints in (
        (rotations, root, missed),
        (rest, rest_root, forward_kinematics(rest, rest_root, offsets)),
    ):
        turn, shift = rigid_points_registration(joints, targets, weights=pinned + 1e-9)
        mean_shift = ((targets - joints) * pinned[..., None]).sum(-2) / pinned.sum(-1).clamp(min=1)[:, None]
        turn = torch.where(enough[..., None], turn, torch.eye(3, dtype=torch.float64))
        aligned = pose.clone()
        aligned[:, 0] = turn @ pose[:, 0]
        starts.append((aligned, torch.where(enough, (turn @ pelvis[..., None])[..., 0] + shift, pelvis + mean_shift)))
    return starts


def _pelvis_restarts(rotations, root, offsets, targets, pinned) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Starting poses for poses that missed (as _whole_body_restarts): the pelvis turned alone by each of
    the cube's turns (_CUBE_TURNS), its children keeping their world rotations, so the legs and spine keep
    their directions while the hips and the spine's base move round. A near-solution with the pelvis the
    wrong way round (the legs crossed under it, each knee reached by the other hip) leaves its basin only so."""
    del offsets, targets, pinned  # the same signature as _whole_body_restarts
    starts = []
    for turn in _CUBE_TURNS:
        turned = rotations.clone()
        turned[:, 0] = turn @ rotations[:, 0]
        undo = rotations[:, 0].transpose(-1, -2) @ turn.T @ rotations[:, 0]
        for child in CHILDREN[0]:
            turned[:, child] = undo @ rotations[:, child]
        starts.append((turned, root))
    return starts


def _cube_turns() -> list[torch.Tensor]:
    """The 23 turns (3, 3) other than the identity that map a cube onto itself: spread over all rotations,
    no two closer than 90 degrees."""
    turns = []
    for order in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            turn = torch.zeros(3, 3, dtype=torch.float64)
            turn[range(3), order] = torch.tensor(signs, dtype=torch.float64)
            if torch.linalg.det(turn) > 0 and not torch.equal(turn, torch.eye(3, dtype=torch.float64)):
                turns.append(turn)
    return turns


_CUBE_TURNS = _cube_turns()


def _turn_towards_facing(rotations, root, offsets, facing, facing_keyed, radius: float):
    """Each facing keyframe's heading change spread over the frames around it (falloff_weights) as a turn
    of the whole body about the vertical through the pelvis, so the reach step starts facing the right way."""
    joints = forward_kinematics(rotations, root, offsets)  # (batch, frames, 22, 3)
    change = heading_change(facing[None], body_headings(joints))
    change = torch.where(facing_keyed[None], change, torch.zeros_like(change))
    turn = torch.einsum("tf,bf->bt", falloff_weights(facing_keyed, radius), change)  # (batch, frames)
    axis = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    rotations = rotations.clone()
    rotations[:, :, 0] = rotvec_to_rotmat(turn[..., None] * axis) @ rotations[:, :, 0]
    return rotations


def _spread_pose_change(rotations, root, keyed: torch.Tensor, key_rot, key_root, radius: float):
    """rotations (batch, frames, 22, 3, 3) and root (batch, frames, 3) moved towards the poses key_rot
    (batch, k, 22, 3, 3), key_root (batch, k, 3) of the frames `keyed` (k,): each key's local change of
    rotation (as a rotation vector) and of the root, weighted by falloff_weights (1 at the key, 0 at the
    other keys), summed over the keys and applied to each frame. The keyed frames take their poses exactly."""
    frames = rotations.shape[1]
    mask = torch.zeros(frames, dtype=torch.bool)
    mask[keyed] = True
    weights = falloff_weights(mask, radius)[:, keyed]  # (frames, k)
    change = rotmat_to_rotvec(rotations[:, keyed].transpose(-1, -2) @ key_rot)  # (batch, k, 22, 3)
    turned = rotations @ rotvec_to_rotmat(torch.einsum("tk,bkjc->btjc", weights, change))
    moved = root + torch.einsum("tk,bkc->btc", weights, key_root - root[:, keyed])
    turned[:, keyed], moved[:, keyed] = key_rot, key_root
    return turned, moved


def _lead_root(root: torch.Tensor, keyed: list[int], key_root: torch.Tensor, smoothing: float) -> torch.Tensor:
    """The root path (batch, frames, 3) corrected (velocity-ratio rule, refinement.correct_path) to pass
    horizontally through the roots key_root (batch, k, 3) of the poses that meet the keyframes at the
    frames `keyed`: the body arrives where a key of another joint (a hand, a foot) needs it along the
    whole path between keys, not in the falloff window around it; a hand keyed 1 m from where the
    network put the body is reached by going there, not by a lunge. Root keyframes are met already, so
    their frames stay where they are; rising and crouching (the vertical part) stay local."""
    goal = root[:, keyed].clone()
    goal[..., [0, 2]] = key_root[..., [0, 2]]
    led = torch.cat([correct_path(root[b : b + 1], keyed, goal[b])[0] for b in range(root.shape[0])])
    # The correction is slow by nature (metres over seconds); where the motion stands still the rule
    # spreads it uniformly, which starts and stops in one frame: smoothed, through the keys.
    correction = led - root
    smooth = torch.stack(
        [smooth_through(correction[b : b + 1], keyed, correction[b, keyed], smoothing)[0] for b in range(root.shape[0])]
    )
    return root + smooth


def reach_keyframes(
    rotations, root, offsets, targets, pinned, fps: float, config: ReachConfig, facing=None, facing_keyed=None,
    witnesses=(),
):  # fmt: skip
    """The motion bent towards its keyframes over the frames around them: each keyed frame is posed alone
    by reach_pose (its joints met to float precision; as near as the skeleton gets where a target is out of
    reach); the root path is corrected to arrive horizontally where those poses stand (_lead_root), and
    each pose's remaining change of every joint's rotation and of the root is spread over the frames
    around it with a raised cosine (refinement.falloff_weights: 1 at the key, 0 at the other keys), so
    the whole chain (spine, shoulder, elbow, root) reaches over the window instead of one joint at one
    frame. facing (frames,) headings (radians) where facing_keyed (frames,) is set: the body turns towards
    them over the same window and meets them at their frames. witnesses: (frame, rotations (22, 3, 3), root
    (3,)) poses that meet the keys of their frames (KeyPlan.poses), where a frame's pose starts again when it
    misses from the motion's own."""
    frames = rotations.shape[1]
    if facing is None or facing_keyed is None:
        facing = torch.zeros(frames, dtype=torch.float64)
        facing_keyed = torch.zeros(frames, dtype=torch.bool)
    if not (pinned.any() or facing_keyed.any()):
        return rotations, root
    batch = rotations.shape[0]
    radius = config.falloff * fps
    if facing_keyed.any():
        rotations = _turn_towards_facing(rotations, root, offsets, facing, facing_keyed, radius)
    forward = heading_vectors(facing)  # (frames, 3)
    # Where the keyframes can be met: their frames posed alone first. A key out of reach then spreads
    # the change the body can make towards it, not the one it cannot.
    keyed = torch.nonzero(pinned.any(-1) | facing_keyed).flatten()
    k = len(keyed)
    witness = None
    if witnesses:
        position = {frame: i for i, frame in enumerate(keyed.tolist())}
        witness = (rotations[:, keyed].clone(), root[:, keyed].clone(), torch.zeros(batch, k, dtype=torch.bool))
        for frame, pose, pelvis in witnesses:
            if frame in position:
                i = position[frame]
                witness[0][:, i], witness[1][:, i], witness[2][:, i] = (
                    torch.as_tensor(pose),
                    torch.as_tensor(pelvis),
                    True,
                )
        witness = (
            witness[0].reshape(batch * k, NUM_JOINTS, 3, 3),
            witness[1].reshape(batch * k, 3),
            witness[2].reshape(-1),
        )
    key_rot, key_root = reach_pose(
        rotations[:, keyed].reshape(batch * k, NUM_JOINTS, 3, 3),
        root[:, keyed].reshape(batch * k, 3),
        offsets,
        targets[keyed].repeat(batch, 1, 1),
        pinned[keyed].repeat(batch, 1).to(torch.float64),
        config.iterations,
        forward[keyed].repeat(batch, 1),
        facing_keyed[keyed].repeat(batch).to(torch.float64),
        config,
        witness,
    )
    key_rot, key_root = key_rot.reshape(batch, k, NUM_JOINTS, 3, 3), key_root.reshape(batch, k, 3)
    root = _lead_root(root, keyed.tolist(), key_root, config.lead_smoothing)
    # The whole pose follows: each keyed frame's change of every joint's rotation and of the root (from
    # the motion to the pose that meets the key) is spread over the frames around it, so the spine,
    # shoulder and root lean in with the limb instead of jumping at the key's one frame.
    rotations, root = _spread_pose_change(rotations, root, keyed, key_rot, key_root, radius)
    return rotations, root
