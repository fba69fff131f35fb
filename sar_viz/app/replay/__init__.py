"""A recorded run in the browser: the replay server (`replay_app`) and the static export
(`export`)."""
