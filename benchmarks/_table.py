"""The benchmarks' common ending: print a table and write it to a file."""

import os


def write_table(lines, path):
    """Print ``lines`` (a list of str) and write them to ``path``, creating its folder."""
    text = "\n".join(lines)
    print(text)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        fh.write(text + "\n")
