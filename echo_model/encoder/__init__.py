"""The event encoder f_theta both models share (paper Sec. IV-B): (B, 6, H, W) voxel volume -> (B, 64, D) tokens.
`echo-train pretrain` trains it (echo_model.pretrain); the policy starts from its weights (echo_model.policy)."""
