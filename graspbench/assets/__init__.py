"""The offline asset pipeline: meshes, recipes, convex decomposition, imports and object checks.

``graspbench objects build`` and ``graspbench objects import`` write the shipped sets under
``objects/`` with it; the simulation (``graspbench.sim``) only reads what it wrote, except
that a plain folder of meshes given as an object set is decomposed once and cached.
"""

BUILT_SETS = ("household", "adversarial", "train")
"""Shipped sets generated from graspbench's recipes (``objects build``)."""
IMPORTED_SETS = ("egad", "vgn-pile", "vgn-packed", "vgn-train")
"""Shipped sets imported from the field's published meshes (``objects import``)."""
HELD_OUT_SETS = ("heldout",)
"""Shipped sets kept out of every training pool and every choice, to be evaluated once per
checkpoint: objects moved out of an imported set (see ``objects/heldout/README.md``)."""
SCALE_RULES = ("none", "egad")
"""How ``objects import`` sizes a mesh after its unit scale (see ``importer.egad_scale``)."""
MASS_RULES = ("source", "density")
"""Where an imported object's mass comes from (see ``importer.ImportSettings``)."""
