"""Pure geometry: convex shapes, GJK distance, enclosing spheres, frames and rotations."""
