# expect: world-short-vector.yaml: bounds.min_m: must have at least 3 elements, got 2
version: 1
bounds: {min_m: [0, 0], max_m: [10, 10, 2.5]}
