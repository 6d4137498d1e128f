"""Child process that runs CoACD on one mesh: ``python -m graspbench.assets.decompose_worker``.

CoACD aborts the whole process on some degenerate meshes, so graspbench never runs it in
its own process. Arguments: input OBJ, output OBJ, seed. Exit status 0 on success, 3 when
CoACD returns no parts; the output holds one ``o`` group per convex part.
"""

from __future__ import annotations

import sys

from graspbench.assets.meshes import (
    DECOMPOSITION_MAX_PARTS,
    DECOMPOSITION_THRESHOLD,
    obj_text,
    read_obj,
)

NO_PARTS_EXIT = 3


def main(argv: list[str]) -> int:
    """Decompose ``argv[0]`` into ``argv[1]`` with seed ``argv[2]``."""
    import coacd

    source, target, seed = argv[0], argv[1], int(argv[2])
    vertices, faces = read_obj(source)
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(vertices, faces),
        threshold=DECOMPOSITION_THRESHOLD,
        max_convex_hull=DECOMPOSITION_MAX_PARTS,
        seed=seed,
    )
    parts = [(v, f) for v, f in parts if len(f)]
    if not parts:
        return NO_PARTS_EXIT
    with open(target, "w") as handle:
        handle.write(obj_text(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
