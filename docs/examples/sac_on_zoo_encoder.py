import gymnasium as gym
from stable_baselines3 import SAC

from srlfd.wrappers import FrozenEncoder, ShapedReward  # importing srlfd registers srlfd/Reacher-v0

env = gym.make("srlfd/Reacher-v0", goal=(0.10, 0.08))  # one task; observations: 64×64×3 uint8 frames
env = FrozenEncoder(ShapedReward(env), "srlfd-reacher-s16")  # observations: [φ(o_{t−1}), φ(o_t)], 16 floats
model = SAC("MlpPolicy", env, learning_rate=1e-3, seed=0).learn(total_timesteps=20_000)
obs, info = env.reset(seed=1)
done = False
while not done:  # a plain gymnasium loop on the same wrapper
    obs, reward, terminated, truncated, info = env.step(model.predict(obs, deterministic=True)[0])
    done = terminated or truncated
print("reached the goal" if info["is_success"] else "missed the goal")
