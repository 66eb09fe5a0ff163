"""The small MJX population of the sharding tests (tests/test_sharding.py,
tests/test_distributed.py): four mutated fore-leg modules with the seed hind legs and
CPG, 25 ticks on the flat scene. Imported by their subprocesses (not a test module)."""
import jax

from neuroevo.core import network
from neuroevo.evolution import variation
from neuroevo.simulation import modules, rollout
from neuroevo.simulation.envs import ers7


def population():
    """``(env, spec, pop)``: the ERS-7 env, its rollout spec and a (4,) population."""
    layout = modules.RobotLayout(modules.LegLayout(max_hidden=1))
    env = ers7.ERS7Env(scene="ers7_scene.xml", init_noise=0.02)
    spec = rollout.make_spec(layout, ers7.default_io())
    fore = network.as_jax(modules.seed_leg_genome("fore", layout.leg))
    hind = network.as_jax(modules.seed_leg_genome("hind", layout.leg))
    coord = network.as_jax(modules.coordination_genome(2.2, 125.0, 1.05))
    params = variation.default_variation_params(max_hidden=1)
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    fores = jax.vmap(lambda k: variation.mutate(k, fore, params))(keys)
    pop = jax.vmap(modules.assemble, in_axes=(0, None, None))(fores, hind, coord)
    return env, spec, pop
