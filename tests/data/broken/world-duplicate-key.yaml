# expect: world-duplicate-key.yaml: line 4: duplicate key 'bounds'
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
bounds: {min_m: [0, 0, 0], max_m: [20, 10, 2.5]}
