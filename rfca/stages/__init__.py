"""A run's stages, a module each: the specimen stage (``specimen``) and the test stage (``test``),
both launching their engine decks through ``launch``; ``rfca.runner`` composes them into a run."""
