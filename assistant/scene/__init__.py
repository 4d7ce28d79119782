"""The simulated tabletop: PyBullet world, object catalog, camera, relation oracle, scene generator."""
