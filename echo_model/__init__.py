"""ECHO models: the shared event encoder (encoder/), its pretraining (pretrain/), the policy (policy/), and the
one training engine both run on (training/). Named settings: echo_model.recipes."""
