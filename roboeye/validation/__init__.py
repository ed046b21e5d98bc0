"""Validation of everything a person gives roboeye, one module per kind of input.

- `numbers`: a number or an array is finite and within its range (shared by the others);
- `arguments`: argparse `type=` functions (finite, in-range floats and ints, lists, ports);
- `documents`: bounded readers of JSON, YAML and TOML files and lines (size, nesting depth,
  huge integers, non-finite numbers, not UTF-8, not a regular file).

Every failure is a `roboeye.errors.UserError` (or argparse's usage error) whose one line names
the file, field or argument, the value and what was expected.
"""
