import numpy as np, sys
from vlpr_bridge.envs import make_env
from vlpr_bridge.policy_io import load_policy
env_id = sys.argv[1]; trial = int(sys.argv[2])
env = make_env(env_id, state="perception")
pol, _ = load_policy("policies/sac-oracle-mixed/policy.safetensors")
inner = env.unwrapped
obs, info = env.reset(seed=5000 + trial)
last = {}
real = inner._env
class Proxy:
    def __getattr__(self, n): return getattr(real, n)
    def step(self, a, probs=None):
        o, r, te, tr, inf = real.step(a, probs=probs)
        last["o"] = np.asarray(o, dtype=np.float32)
        return o, r, te, tr, inf
inner._env = Proxy()
def ang(a, b):
    a = a / (np.linalg.norm(a) + 1e-9); b = b / (np.linalg.norm(b) + 1e-9)
    return np.degrees(np.arccos(np.clip(a @ b, -1, 1)))
t = 0
while True:
    a = pol.act(obs)
    obs, r, term, trunc, info = env.step(a)
    so = last["o"]; t += 1
    p = info["perception"]
    print(f"{t:3d} a=({a[0]:+.2f},{a[1]:+.2f}) ins {info['inserted_mm']:6.1f} conf {p['confidence']:.2f} lift {p['lift_confidence']:.2f} dir {ang(obs[3:6], so[3:6]):5.1f} bend {ang(obs[6:9], so[6:9]):5.1f} pos {np.abs(obs[0:3]-so[0:3]).max():.3f} branch {info.get('tip_branch')}")
    if term or trunc:
        break
