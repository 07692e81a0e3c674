"""Batched CEM planning, receding-horizon MPC episodes and the oracle world model."""
