"""Warp kernels of the differentiable rollout (:mod:`m2oe.backends.newton.diff`): putting back the
body forces Featherstone converts in place, and moving wheel contacts onto the wheel's axis plane
so that their gradients stay smooth.  Their reasons are in that module's docstring."""

import newton
import warp as wp


@wp.kernel
def restore_public_body_force(
    body_q_com: wp.array[wp.transform],
    body_solve_origin: wp.array[wp.vec3],
    body_f_ext: wp.array[wp.spatial_vector],
):
    # Inverse of the in-place conversion in Featherstone's eval_rigid_tau:
    # f_ext = -(force, torque + x_com_s × force), with x_com_s = com - solve origin.
    tid = wp.tid()
    f_ext = body_f_ext[tid]
    x = wp.transform_get_translation(body_q_com[tid]) - body_solve_origin[tid]
    force = -wp.spatial_top(f_ext)
    body_f_ext[tid] = wp.spatial_vector(force, -wp.spatial_bottom(f_ext) - wp.cross(x, force))


@wp.func
def _rim_point_to_axis(
    shape: int,
    point: wp.vec3,
    outward: wp.vec3,
    body_q: wp.array[wp.transform],
    shape_body: wp.array[int],
    shape_type: wp.array[int],
    shape_transform: wp.array[wp.transform],
    shape_scale: wp.array[wp.vec3],
    margin: float,
) -> wp.vec4:
    # (point on the axis, margin + radius) for a contact on a cylinder's curved side; else unchanged.
    if shape < 0 or shape_type[shape] != int(newton.GeoType.CYLINDER):
        return wp.vec4(point[0], point[1], point[2], margin)
    body = shape_body[shape]
    to_body = shape_transform[shape]
    if body >= 0:
        to_world = body_q[body] * to_body
    else:
        to_world = to_body
    local = wp.transform_point(wp.transform_inverse(to_body), point)
    radius = shape_scale[shape][0]
    radial = wp.vec3(local[0], local[1], 0.0)
    outward_local = wp.quat_rotate_inv(wp.transform_get_rotation(to_world), outward)
    if wp.length(radial) < 0.5 * radius or wp.dot(wp.normalize(radial), outward_local) < 0.99:
        return wp.vec4(point[0], point[1], point[2], margin)
    on_axis = wp.transform_point(to_body, wp.vec3(0.0, 0.0, local[2]))
    return wp.vec4(on_axis[0], on_axis[1], on_axis[2], margin + wp.length(radial))


@wp.kernel
def wheel_contacts_on_axis(
    body_q: wp.array[wp.transform],
    shape_body: wp.array[int],
    shape_type: wp.array[int],
    shape_transform: wp.array[wp.transform],
    shape_scale: wp.array[wp.vec3],
    count: wp.array[int],
    shape0: wp.array[int],
    shape1: wp.array[int],
    normal: wp.array[wp.vec3],
    point0: wp.array[wp.vec3],
    point1: wp.array[wp.vec3],
    margin0: wp.array[float],
    margin1: wp.array[float],
):
    # Newton reports a cylinder's rim contact as a point fixed on the cylinder, so the tape reads a
    # turning wheel as carrying its contact point round with it (a spurious rolling torque).  As for
    # capsules, the contact becomes a point on the axis plus the radius along the contact normal:
    # the same force at detection, and a contact that stays under the axle as the wheel turns.
    tid = wp.tid()
    if tid >= count[0]:
        return
    n = normal[tid]  # from shape 0 towards shape 1
    a = _rim_point_to_axis(
        shape0[tid], point0[tid], n, body_q, shape_body, shape_type, shape_transform, shape_scale, margin0[tid]
    )
    b = _rim_point_to_axis(
        shape1[tid], point1[tid], -n, body_q, shape_body, shape_type, shape_transform, shape_scale, margin1[tid]
    )
    point0[tid] = wp.vec3(a[0], a[1], a[2])
    margin0[tid] = a[3]
    point1[tid] = wp.vec3(b[0], b[1], b[2])
    margin1[tid] = b[3]
