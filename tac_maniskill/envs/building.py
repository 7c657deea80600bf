"""Turn generator geometry (``tac_maniskill.assets.shapes``) into SAPIEN / ManiSkill builders."""

from __future__ import annotations

import sapien
import sapien.render

from tac_maniskill.assets.hulls import hull_files
from tac_maniskill.assets.shapes import BoxShape, CylinderShape, LinkGeometry, MeshShape, SphereShape


def add_link_geometry(builder, geom: LinkGeometry, material: sapien.physx.PhysxMaterial | None = None, density: float = 500.0) -> None:
    """Add every shape of ``geom`` to an actor or link builder as a visual and a collision.

    Primitives become PhysX primitives; a ``MeshShape`` gets its watertight mesh as the visual
    and its cached coacd hulls (built on first use) as convex collisions.
    """
    render_mat = sapien.render.RenderMaterial(base_color=list(geom.color))
    for shape in geom.shapes:
        if isinstance(shape, BoxShape):
            pose = sapien.Pose(p=shape.pos, q=shape.quat)
            builder.add_box_collision(pose, half_size=shape.half_size, material=material, density=density)
            builder.add_box_visual(pose, half_size=shape.half_size, material=render_mat)
        elif isinstance(shape, CylinderShape):
            pose = sapien.Pose(p=shape.pos, q=shape.quat)
            builder.add_cylinder_collision(pose, radius=shape.radius, half_length=shape.half_length, material=material, density=density)
            builder.add_cylinder_visual(pose, radius=shape.radius, half_length=shape.half_length, material=render_mat)
        elif isinstance(shape, SphereShape):
            pose = sapien.Pose(p=shape.pos)
            builder.add_sphere_collision(pose, radius=shape.radius, material=material, density=density)
            builder.add_sphere_visual(pose, radius=shape.radius, material=render_mat)
        elif isinstance(shape, MeshShape):
            visual, hulls = hull_files(shape.mesh, shape.key)
            for hull in hulls:
                builder.add_convex_collision_from_file(str(hull), material=material, density=density)
            builder.add_visual_from_file(str(visual), material=render_mat)
        else:
            raise TypeError(f"unknown shape {shape!r}")
