# expect: world-degenerate-polyhedron.yaml: obstacles[0].polyhedron.vertices_m:
# (all vertices lie in the plane z = 0: no volume)
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
obstacles:
  - {id: flat, polyhedron: {vertices_m: [[5, 5, 0], [6, 5, 0], [5.5, 6, 0], [5.2, 5.4, 0]]}}
