"""The team MPC (paper Sec. VI): `team` composes the blocks (`partition` decides them, `block`
builds each one's NLP, `window` the terrain window it reads, `instance` holds one tick's block)
and solves them in one or two processes (`pool`); each block starts from `warm` (the last
iterates) or `rollouts` (cold guesses), and falls back through `fallback`, checked by `checks`."""
