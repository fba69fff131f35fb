"""The team MPC (paper Sec. VI): `team` composes the blocks (`partition` decides them, `block`
builds each one's NLP, `window` the terrain window it reads) and solves them in one or two
processes (`pool`)."""
