"""LeWM / DA-LeWM world models: ViT encoder, AdaLN-zero action-conditioned predictor, SIGReg, the
auxiliary heads, presets and variants (config), checkpoints, and the planner's LatentWorldModel.

Submodules are imported where needed (``dalewm.model.config`` stays cheap for the sweep schema).
"""
