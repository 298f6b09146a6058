"""The deformation model every simulation shares: PriMo prisms, the energy terms that act on
them (contact barrier, string lengths) and the collision queries (paper sections 4 and 6.2)."""
