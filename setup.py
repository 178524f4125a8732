"""legged_lbc: learning-by-cheating locomotion in MuJoCo on a CPU."""

from pathlib import Path

from setuptools import find_packages, setup

requirements = [
    line.strip()
    for line in (Path(__file__).parent / "requirements.txt").read_text().splitlines()
    if line.strip() and not line.startswith("#")
]

setup(
    name="legged_lbc",
    version="0.1.0",
    description="Teacher-student (learning by cheating) legged locomotion with MuJoCo and rsl_rl",
    packages=find_packages(include=["legged_lbc", "legged_lbc.*"]),
    package_data={"legged_lbc": ["actuators/*.c"]},   # the actuator-net physics callback, compiled on first use
    python_requires=">=3.10",
    install_requires=requirements,
)
