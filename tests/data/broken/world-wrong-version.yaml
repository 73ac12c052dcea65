# expect: world-wrong-version.yaml: version: unsupported version 2, expected 1
version: 2
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
