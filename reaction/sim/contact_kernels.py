"""Warp kernels that sort solver contacts into per-body partner and ground forces."""

from __future__ import annotations

import warp as wp


@wp.kernel
def accumulate_contact_forces(
    contact_count: wp.array[wp.int32],
    contact_shape0: wp.array[wp.int32],
    contact_shape1: wp.array[wp.int32],
    contact_force: wp.array[wp.spatial_vector],
    shape_body: wp.array[wp.int32],
    bodies_per_humanoid: int,
    humanoids_per_world: int,
    # outputs, flattened (world * humanoids * bodies) rows
    partner_force_w: wp.array[wp.vec3],
    ground_force_w: wp.array[wp.vec3],
    partner_contacts_per_world: wp.array[wp.int32],
    cross_world_contacts: wp.array[wp.int32],
):
    """One thread per contact slot; slots past the live count do nothing.

    Newton reports the force on shape 0 (spatial top = force in N, world frame); shape 1 gets
    the opposite. Body indices are ``(world * H + humanoid) * B + body`` by construction.
    """
    i = wp.tid()
    if i >= contact_count[0]:
        return
    body0 = shape_body[contact_shape0[i]]
    body1 = shape_body[contact_shape1[i]]
    force = wp.spatial_top(contact_force[i])
    bodies_per_world = bodies_per_humanoid * humanoids_per_world
    if body0 < 0 and body1 < 0:
        return
    if body0 < 0 or body1 < 0:
        # Ground contact: whichever side is a body receives the force acting on it.
        if body0 >= 0:
            wp.atomic_add(ground_force_w, body0, force)
        else:
            wp.atomic_add(ground_force_w, body1, -force)
        return
    world0 = body0 // bodies_per_world
    world1 = body1 // bodies_per_world
    if world0 != world1:
        wp.atomic_add(cross_world_contacts, 0, 1)
        return
    humanoid0 = body0 // bodies_per_humanoid
    humanoid1 = body1 // bodies_per_humanoid
    if humanoid0 == humanoid1:
        return  # self-contact
    wp.atomic_add(partner_force_w, body0, force)
    wp.atomic_add(partner_force_w, body1, -force)
    wp.atomic_add(partner_contacts_per_world, world0, 1)
