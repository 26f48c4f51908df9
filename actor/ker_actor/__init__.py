"""MuJoCo Fetch actors for the KER/GER system.

Modules, in the order data flows (Acme's actor / adder / variable-source split):
- ``config``: the actor's settings, defaults from the paper's DDPG+HER set-up;
- ``wire``: the gRPC stubs, generated from ``proto/`` (the one source of truth);
- ``policy``: the numpy forward pass of the learner's actor network, and exploration;
- ``variable_source``: keeps the newest policy the learner publishes;
- ``rollout``: steps M envs together with batched inference and cuts episodes;
- ``adder``: streams episodes to the replay server, resending what was not acknowledged;
- ``evaluation``: when an eval actor runs its rounds (every N real env steps), and their log;
- ``cli``: ``ker-actor``, which runs P processes of the above.
"""
