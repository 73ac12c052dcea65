# expect: world-too-few-vertices.yaml: obstacles[0].polyhedron.vertices_m: must have at least 4 elements, got 3
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
obstacles:
  - {id: tri, polyhedron: {vertices_m: [[5, 5, 0], [6, 5, 0], [5.5, 6, 1]]}}
