"""One-off experiments whose figures a note or a model card quotes; each says what it measured."""
