"""Edit mode: the edit state and its commands (`editing`) and the Edit folder (`panel`)."""
