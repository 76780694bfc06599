"""``structure.*``, ``tensegrity.*``, ``formfinding.*``: the Structure value, tensegrity topologies,
form-finding and stability.

Modules, lowest first (each imports only the ones above it, and the engine):

* :mod:`.mesh` - meshes of a structure (trimesh) for any viewer;
* :mod:`.model` - the immutable :class:`~.model.Structure` value, its validation, networkx and JSON;
* :mod:`.spine_design`, :mod:`.tensegrity` - the spine's design geometry (balanced overlap and
  stagger), the paper's spine and the twisted prism;
* :mod:`.matrices` - the form-finding matrices and eigenvalue helpers;
* :mod:`.force_density`, :mod:`.gauss_newton`, :mod:`.symmetry`, :mod:`.adaptive`,
  :mod:`.stability` - the force density method, the adaptive force density method (its
  Gauss-Newton, on all nodes or one per symmetry orbit), stability;
* :mod:`.formfinding` - the public form-finding names in one place;
* :mod:`.nodes` - the node types, thin wrappers over the above.

Other subpackages import :class:`Structure` from :mod:`.model`.
"""
