"""CoAssembly-v0 was replaced by :mod:`hri_games.envs.coassembly_v1`.

v1 changed results (a termination penalty in the rewards, the human's impedance action scale,
numeric infos, Gymnasium's vector seeding), so v0 is not kept: importing this module raises an
error that names the successor (its Version History says what changed).
"""

raise ImportError(
    "hri_games.envs.coassembly_v0 was replaced by hri_games.envs.coassembly_v1 (ids "
    "'hri_games/CoAssembly-v1', 'hri_games/CoAssemblyRobot-v1', 'hri_games/CoAssemblyHuman-v1'); "
    "see the Version History of hri_games.envs.coassembly_v1 for what changed"
)
