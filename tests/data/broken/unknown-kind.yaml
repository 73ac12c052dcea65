# expect: unknown-kind.yaml: cannot tell the kind of file
version: 1
colour: red
