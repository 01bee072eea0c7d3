"""Trajectory prediction as research: the ETH/UCY data, the predictors (Social-PEC and the
baselines), their forecast scores, the leave-one-out evaluation and training."""
