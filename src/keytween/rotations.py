"""The rotation conversions the skeleton, the solve and the BVH export use, in plain torch.

These are RoMa's (naver/roma 1.8, BSD-3-Clause, Copyright (c) 2020 NAVER Corp.) functions of the same
names, operation for operation, so results are bit-identical to it (tests/test_rotations.py compares
every one); forward only (nothing here is differentiated through the solve). They are written out
because importing roma imports torch._dynamo, about a second of every command's start. Quaternions are
XYZW, as RoMa's.
"""

from __future__ import annotations

import math

import torch

# Horn's closed-form Procrustes (special_procrustes): the relative eigenvalue gap below which an eigenvalue
# counts as repeated, and the relative offset of the inverse iteration's shift (RoMa's _GAP_TOL, _SHIFT).
_GAP_TOL = 1e-7
_SHIFT = 1e-13
_HORN_MAPS: dict[torch.device, torch.Tensor] = {}


def _flat(tensor: torch.Tensor, end_dim: int) -> tuple[torch.Tensor, torch.Size]:
    """The tensor with its batch dimensions (up to end_dim) flattened into one (added if none)."""
    batch_shape = tensor.shape[: end_dim + 1]
    return (tensor.flatten(end_dim=end_dim) if len(batch_shape) > 0 else tensor.unsqueeze(0)), batch_shape


def _unflat(tensor: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
    return tensor.reshape(batch_shape + tensor.shape[1:]) if len(batch_shape) > 0 else tensor.squeeze(0)


def rotvec_to_rotmat(rotvec: torch.Tensor, epsilon: float = 1e-6) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3): Rodrigues' formula, first order below epsilon."""
    rotvec, batch_shape = _flat(rotvec, -2)
    theta = torch.norm(rotvec, dim=-1)
    is_angle_small = theta < epsilon
    axis = rotvec / torch.clamp_min(theta[..., None], epsilon)
    kx, ky, kz = axis[:, 0], axis[:, 1], axis[:, 2]
    sin_theta = torch.sin(theta)
    one_minus_cos_theta = 1 - torch.cos(theta)
    xs, ys, zs = kx * sin_theta, ky * sin_theta, kz * sin_theta
    xyc = kx * ky * one_minus_cos_theta
    xzc = kx * kz * one_minus_cos_theta
    yzc = ky * kz * one_minus_cos_theta
    xxc = kx**2 * one_minus_cos_theta
    yyc = ky**2 * one_minus_cos_theta
    zzc = kz**2 * one_minus_cos_theta
    rodrigues = torch.stack(
        [1 - yyc - zzc, xyc - zs, xzc + ys, xyc + zs, 1 - xxc - zzc, -xs + yzc, xzc - ys, xs + yzc, 1 - xxc - yyc],
        dim=-1,
    ).reshape(-1, 3, 3)
    xs, ys, zs = rotvec[:, 0], rotvec[:, 1], rotvec[:, 2]
    one = torch.ones_like(xs)
    first_order = torch.stack([one, -zs, ys, zs, one, -xs, -ys, xs, one], dim=-1).reshape(-1, 3, 3)
    return _unflat(torch.where(is_angle_small[:, None, None], first_order, rodrigues), batch_shape)


def rotmat_to_unitquat(rotation: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) of rotation matrices (..., 3, 3): Markley's variant of Shepperd's method."""
    (a11, a12, a13), (a21, a22, a23), (a31, a32, a33) = (
        row.unbind(-1) for row in rotation.transpose(-1, -2).unbind(-2)
    )
    # x[..., i, :] = 4 q_i q, from A = R^T (Markley 2008, eq. 8); the one of largest 4 q_i^2 is normalized.
    x = torch.stack(
        [
            1 + a11 - a22 - a33, a12 + a21, a13 + a31, a23 - a32,
            a21 + a12, 1 + a22 - a33 - a11, a23 + a32, a31 - a13,
            a31 + a13, a32 + a23, 1 + a33 - a11 - a22, a12 - a21,
            a23 - a32, a31 - a13, a12 - a21, 1 + a11 + a22 + a33,
        ],
        dim=-1,
    ).unflatten(-1, (4, 4))  # fmt: skip
    i = x.diagonal(dim1=-2, dim2=-1).argmax(dim=-1)
    x_i = torch.gather(x, -2, i[..., None, None].expand(*i.shape, 1, 4))[..., 0, :]
    return x_i / torch.norm(x_i, dim=-1, keepdim=True)


def _inv_sinc(x: torch.Tensor) -> torch.Tensor:
    """x / sin(x), by its Taylor expansion below 2 eps^(1/6)."""
    threshold = 2.0 * torch.finfo(x.dtype).eps ** (1 / 6)
    mask = torch.abs(x) < threshold
    denominator = torch.where(mask, torch.ones_like(x), torch.sin(x))
    return torch.where(mask, 1 + x**2 / 6 + 7 * x**4 / 360, x / denominator)


def _sinc(x: torch.Tensor) -> torch.Tensor:
    """sin(x) / x, by its Taylor expansion below 2 eps^(1/6)."""
    threshold = 2.0 * torch.finfo(x.dtype).eps ** (1 / 6)
    mask = torch.abs(x) < threshold
    denominator = torch.where(mask, torch.ones_like(x), x)
    return torch.where(mask, 1 - x**2 / 6 + x**4 / 120, torch.sin(x) / denominator)


def rotvec_to_unitquat(rotvec: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) of rotation vectors (..., 3)."""
    rotvec, batch_shape = _flat(rotvec, -2)
    norms = torch.norm(rotvec, dim=-1)
    scale = _sinc(norms / 2) / 2.0
    return _unflat(torch.cat((scale[:, None] * rotvec, torch.cos(norms / 2)[:, None]), dim=-1), batch_shape)


def quat_product(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """The Hamilton products p q of quaternions (..., 4)."""
    p, q = torch.broadcast_tensors(p, q)
    vector = p[..., None, 3] * q[..., :3] + q[..., None, 3] * p[..., :3] + torch.cross(p[..., :3], q[..., :3], dim=-1)
    last = p[..., 3] * q[..., 3] - torch.sum(p[..., :3] * q[..., :3], axis=-1)
    return torch.cat((vector, last[..., None]), dim=-1)


def unitquat_to_rotvec(quat: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (..., 3) of unit quaternions (..., 4), the shortest arc (angle <= pi)."""
    quat, batch_shape = _flat(quat, -2)
    quat = quat.clone()
    sign = (quat[:, 3] > 0).to(quat.dtype) * 2.0 - 1.0
    quat = quat * sign[:, None]
    half_angle = torch.atan2(torch.norm(quat[:, :3], dim=1), quat[:, 3])
    return _unflat((2.0 * _inv_sinc(half_angle))[:, None] * quat[:, :3], batch_shape)


def rotmat_to_rotvec(rotation: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (..., 3) of rotation matrices (..., 3, 3)."""
    return unitquat_to_rotvec(rotmat_to_unitquat(rotation))


def unitquat_to_rotmat(quat: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4), not normalized first."""
    x, y, z, w = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return torch.stack(
        (
            x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw),
            2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw),
            2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2,
        ),
        dim=-1,
    ).reshape(quat.shape[:-1] + (3, 3))  # fmt: skip


def _horn_map(device: torch.device) -> torch.Tensor:
    """The (9, 16) linear map from a 3x3 matrix M to Horn's symmetric 4x4 matrix N(M) (XYZW quaternions)."""
    if device not in _HORN_MAPS:
        e = torch.eye(9, dtype=torch.float64).reshape(9, 3, 3)
        (m11, m12, m13), (m21, m22, m23), (m31, m32, m33) = (row.unbind(-1) for row in e.unbind(-2))
        horn = torch.stack(
            [
                m11 - m22 - m33, m12 + m21, m13 + m31, m32 - m23,
                m12 + m21, m22 - m11 - m33, m23 + m32, m13 - m31,
                m13 + m31, m23 + m32, m33 - m11 - m22, m21 - m12,
                m32 - m23, m13 - m31, m21 - m12, m11 + m22 + m33,
            ],
            dim=-1,
        )  # fmt: skip
        _HORN_MAPS[device] = horn.to(device)
    return _HORN_MAPS[device]


def _matmul_small(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    # A broadcast multiply-and-sum beats matmul for batches of tiny matrices off the CPU (RoMa's choice).
    if a.device.type == "cpu":
        return a @ b
    return (a[..., :, :, None] * b[..., None, :, :]).sum(dim=-2)


def _det3(x: torch.Tensor) -> torch.Tensor:
    return (x[..., 0, :] * torch.linalg.cross(x[..., 1, :], x[..., 2, :], dim=-1)).sum(dim=-1)


def _symmetric_eigenvector(a: torch.Tensor, lam: torch.Tensor, lam_others: torch.Tensor) -> torch.Tensor:
    """A unit eigenvector of the symmetric matrices a (..., D, D) for eigenvalues lam (...), given estimates of
    the others (..., D - 1): a column of the spectral projector, refined by two steps of inverse iteration."""
    eye = torch.eye(a.shape[-1], dtype=a.dtype, device=a.device)
    norm_a = torch.linalg.matrix_norm(a)
    factors = a[..., None, :, :] - lam_others[..., None, None] * eye
    separated = (lam[..., None] - lam_others).abs() > _GAP_TOL * norm_a[..., None]
    factors = torch.where(separated[..., None, None], factors, eye)
    projector = factors[..., 0, :, :]
    for j in range(1, factors.shape[-3]):
        projector = _matmul_small(projector, factors[..., j, :, :])
    i = projector.diagonal(dim1=-2, dim2=-1).argmax(dim=-1)
    q = torch.gather(projector, -1, i[..., None, None].expand(*i.shape, eye.shape[0], 1))

    def inverse_iteration(q: torch.Tensor, lam: torch.Tensor) -> torch.Tensor:
        shift = lam + _SHIFT * norm_a
        q = torch.linalg.solve_ex(a - shift[..., None, None] * eye, q, check_errors=False)[0]
        return q / q.norm(dim=-2, keepdim=True)

    q = inverse_iteration(q, lam)
    q = inverse_iteration(q, (q * _matmul_small(a, q)).sum(dim=(-2, -1)))
    return q[..., 0]


def _horn_eigenvector(m: torch.Tensor) -> torch.Tensor:
    """The unit quaternion (batch, 4) of the rotation maximizing tr(R^T M), for float64 M (batch, 3, 3):
    the eigenvector of N(M)'s largest eigenvalue, known in closed form from M's singular values."""
    eye3 = torch.eye(3, dtype=m.dtype, device=m.device)
    norm = m.flatten(-2).norm(dim=-1)[..., None, None]
    m = torch.where(norm == 0, eye3 / math.sqrt(3.0), m / norm)
    det = _det3(m)
    s = _matmul_small(m.transpose(-1, -2), m)
    k = s - eye3 / 3
    p = k.flatten(-2).square().sum(dim=-1) / 6
    phi = torch.acos((_det3(k) / (2 * p**1.5).clamp_min(1e-300)).clamp(-1, 1)) / 3
    s1 = (1 / 3 + 2 * p.sqrt() * torch.cos(phi)).sqrt()
    prod = det / s1
    sumsq = (1 - s1 * s1).clamp_min(2 * prod.abs())
    u, v = (sumsq + 2 * prod).sqrt(), (sumsq - 2 * prod).sqrt()
    horn = (m.flatten(-2) @ _horn_map(m.device)).unflatten(-1, (4, 4))
    return _symmetric_eigenvector(horn, s1 + u, torch.stack([s1 - u, -s1 + v, -s1 - v], dim=-1))


def special_procrustes(m: torch.Tensor) -> torch.Tensor:
    """The rotation matrices (..., 3, 3) nearest (Frobenius) to the matrices m (..., 3, 3): Horn's closed form,
    in float64, returned in m's dtype."""
    if m.shape[-2:] != (3, 3) or not m.is_floating_point():
        raise ValueError("special_procrustes takes floating-point 3x3 matrices")
    m, batch_shape = _flat(m, -3)
    q = _horn_eigenvector(m.double())
    rotation = ((q[..., :, None] * q[..., None, :]).flatten(-2) @ _horn_map(m.device).T).unflatten(-1, (3, 3))
    return _unflat(rotation.to(m.dtype), batch_shape)


def rigid_points_registration(
    x: torch.Tensor, y: torch.Tensor, weights: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """The rotation (..., 3, 3) and translation (..., 3) minimizing sum_i w_i |R x_i + t - y_i|^2 for points x
    and targets y (..., N, 3) and weights (..., N) (Kabsch/Umeyama; uniform when None)."""
    if weights is None:
        weights = torch.full((1,), 1 / x.shape[-2], dtype=x.dtype, device=x.device).expand(x.shape[:-1])
    else:
        weights = weights / torch.sum(weights, dim=-1, keepdim=True)
    x_mean = torch.einsum("...k, ...ki -> ...i", weights, x)
    y_mean = torch.einsum("...k, ...ki -> ...i", weights, y)
    centred_x, centred_y = x - x_mean[..., None, :], y - y_mean[..., None, :]
    rotation = special_procrustes(torch.einsum("...k, ...ki, ...kj -> ...ij", weights, centred_y, centred_x))
    return rotation, y_mean - torch.einsum("...ij, ...j -> ...i", rotation, x_mean)


def rotmat_to_euler(convention: str, rotation: torch.Tensor, degrees: bool = False, epsilon: float = 1e-7):
    """Euler angles (..., 3) of rotation matrices (..., 3, 3): convention is three axes, lower case extrinsic
    ('xyz'), upper case intrinsic ('ZYX'); in gimbal lock the third angle is 0."""
    quat = rotmat_to_unitquat(rotation)
    if len(convention) != 3 or set(convention.lower()) - set("xyz"):
        raise ValueError(f"an Euler convention is three of x, y, z; got {convention!r}")
    extrinsic = convention.islower()
    if not extrinsic:
        convention = convention.lower()[::-1]
    quat, batch_shape = _flat(quat, -2)
    i, j, k = ("xyz".index(axis) for axis in convention)
    if i == j or j == k:
        raise ValueError(f"consecutive Euler axes must differ; got {convention!r}")
    symmetric = i == k
    if symmetric:
        k = 3 - i - j
    sign = (i - j) * (j - k) * (k - i) // 2
    if symmetric:
        a, b, c, d = quat[:, 3], quat[:, i], quat[:, j], quat[:, k] * sign
    else:
        a = quat[:, 3] - quat[:, j]
        b = quat[:, i] + quat[:, k] * sign
        c = quat[:, j] + quat[:, 3]
        d = quat[:, k] * sign - quat[:, i]
    first, third = (0, 2) if extrinsic else (2, 0)
    angles = [torch.empty(quat.shape[0], device=quat.device, dtype=quat.dtype) for _ in range(3)]
    angles[1] = 2 * torch.atan2(torch.hypot(c, d), torch.hypot(a, b))
    case1 = torch.abs(angles[1]) <= epsilon
    case2 = torch.abs(angles[1] - math.pi) <= epsilon
    half_sum, half_diff = torch.atan2(b, a), torch.atan2(d, c)
    angles[first] = half_sum - half_diff
    angles[third] = half_sum + half_diff
    angles[2][torch.logical_or(case1, case2)] = 0
    angles[0][case1] = 2 * half_sum[case1]
    angles[0][case2] = 2 * (-1 if extrinsic else 1) * half_diff[case2]
    if not symmetric:
        angles[third] *= sign
        angles[1] -= math.pi / 2
    for index in range(3):
        angle = angles[index]
        angle[angle < -math.pi] += 2 * math.pi
        angle[angle > math.pi] -= 2 * math.pi
        angles[index] = _unflat(torch.rad2deg(angle) if degrees else angle, batch_shape)
    return torch.stack(angles, dim=-1)


def euler_to_rotmat(convention: str, angles: torch.Tensor, degrees: bool = False) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of Euler angles (..., D) about the D axes of convention, lower case
    extrinsic ('xyz'), upper case intrinsic ('ZXY' is Rz @ Rx @ Ry)."""
    angles = [t.squeeze(dim=-1) for t in torch.split(angles, split_size_or_sections=1, dim=-1)]
    if (
        len(convention) != len(angles)
        or set(convention.lower()) - set("xyz")
        or not (convention.islower() or convention.isupper())
    ):
        raise ValueError(
            f"an Euler convention is one axis (x, y, z, all lower or upper case) per angle; got {convention!r}"
        )
    if convention.islower():  # extrinsic: the intrinsic rotations in reverse order
        convention, angles = convention.upper()[::-1], angles[::-1]
    quats = []
    for axis, angle in zip(convention, angles, strict=True):
        if degrees:
            angle = torch.deg2rad(angle)
        rotvec = torch.zeros(angle.shape + torch.Size((3,)), device=angle.device, dtype=angle.dtype)
        rotvec[..., "XYZ".index(axis)] = angle
        quats.append(rotvec_to_unitquat(rotvec))
    quat = quats[0]
    if len(quats) > 1:
        for other in quats[1:]:
            quat = quat_product(quat, other)
        quat = quat / torch.linalg.norm(quat, dim=-1, keepdim=True)
    return unitquat_to_rotmat(quat)
