import torch


def place(env, positions: dict, index: int = 0):
    """Put the agents of env ``index`` at ``positions[group] = [(x, y), ...]``."""
    for g, cells in positions.items():
        s, _ = env.slices[g]
        for k, (x, y) in enumerate(cells):
            env.x[index, s + k] = x
            env.y[index, s + k] = y


def set_targets(env, cells, index: int = 0):
    env.target[index] = False
    for x, y in cells:
        env.target[index, y * env.N + x] = True


def act(env, td, actions: dict, messages: dict | None = None):
    """Step with ``actions[group]`` (list of ints for env 0; every env takes the same actions)."""
    for g, n in zip(env.groups, env.sizes):
        a = torch.tensor(actions.get(g, [4] * n)).expand(env.num_envs, n).clone()
        td.set((g, "action"), a)
        if env.comm_size:
            m = torch.tensor((messages or {}).get(g, [0] * n)).expand(env.num_envs, n).clone()
            td.set((g, "message"), m)
    return env.step(td)["next"]
