"""Scene configuration: the scene file schema, its field vocabulary, and the assembly of a scene into an engine."""
