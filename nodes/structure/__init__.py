"""``structure.*``, ``tensegrity.*``, ``formfinding.*``: the Structure value, tensegrity topologies,
form-finding and stability."""
