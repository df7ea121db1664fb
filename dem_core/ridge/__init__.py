"""Ridge making (source study §4.1): the rubble's placement and profile, the creation loop, the builder, and the achieved profile measured from vertices."""
