"""The ECHO policy (paper Sec. III-A, IV-C, IV-D): prefix-expert flow matching with trajectory context and event
foresight, every Table I row a variant.

config (variants) -> conventions (state / action / observation) -> samples -> model (context, foresight) ->
trainer (the engine's job) -> heldout (offline report) / saved -> rollout (closed loop) -> closed_loop (echo-eval).
"""
