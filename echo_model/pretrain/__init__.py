"""Encoder pretraining (paper Sec. IV-B, V-A): warp + synthesis heads, gate, motion-weighted reconstruction of the
teacher's future features, reversed branch, motion-direction contrast, variance floor.

config (heads, loss, data) -> samples (keystep pairs) -> model (heads + losses) -> trainer (the engine's job) ->
heldout (the report) / saved (a finished run read back)."""
