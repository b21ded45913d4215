"""Install mobimanip: ``pip install torch==2.13.0`` first on a CPU machine, then ``pip install -e .[test]``."""

from pathlib import Path

from setuptools import find_packages, setup

setup(
    name="mobimanip",
    version="0.1.0",
    description="Gymnasium environments and reference policies for reflector-enhanced mobile manipulation",
    long_description=Path(__file__).with_name("README.md").read_text(encoding="utf-8"),
    long_description_content_type="text/markdown",
    license="MIT",
    python_requires=">=3.10",
    packages=find_packages(include=["mobimanip", "mobimanip.*"]),
    package_data={
        "mobimanip": ["scenarios/*.yaml", "maps/*/*.yaml", "maps/*/*.pgm", "maps/*/*/*.yaml",
                      "maps/*/*/*.pgm", "maps/*/*/*.json", "robot_model/*.urdf", "configs/*.yml",
                      "configs/*/*.yml", "policies/models/*/*"],
    },
    install_requires=[
        "numpy>=1.24",
        "gymnasium>=1.0,<2",
        "pybullet>=3.2.5",
        "opencv-python-headless>=4.8",
        "pin>=2.7",
        "pettingzoo>=1.24",
        "torch>=2.0,<3",  # 2.13.0 (the CPU build) satisfies this: install it first
        "stable-baselines3>=2.3",
        "sb3-contrib>=2.3",  # TQC
        "minari[hdf5]>=0.5.4,<0.6",  # demonstrations (mobimanip record); 0.5.4's create_dataset_from_buffers
        "tensorboard>=2.10",  # mobimanip train's logs
        "rliable>=1.2",  # the leaderboard's IQM across training seeds
        "arch>=7,<8",  # rliable 1.2's bootstrap passes random_state=None, which arch 8 refuses
        "pyyaml>=6",
        "tqdm>=4.60",
        "pycocotools>=2.0.7",  # mobimanip detector eval's mAP
        "matplotlib>=3.7",
        "roslibpy>=2.1",  # robot_io's rosbridge backend (its asyncio transport is from 2.1)
        "rosbags>=0.10",  # robot_io's bags: ROS 1 and ROS 2, without ROS
        "scipy>=1.15",  # the results' Wilson and bootstrap intervals (stats.bootstrap's rng= is from 1.15)
        "pandas>=1.5,<3",  # SB3's load_results reads monitor.csv with it; arch 7 does not import beside pandas 3
    ],
    extras_require={"test": ["pytest>=7", "hypothesis>=6", "ruff>=0.4"],
                    "distributed": ["ray[tune]>=2.9"],  # mobimanip sweep --ray
                    "peers": ["panda-gym>=3.0.7,<4"]},  # mobimanip bench --peers
    entry_points={"console_scripts": ["mobimanip=mobimanip.cli:main"]},
    classifiers=[
        "Programming Language :: Python :: 3",
        "Topic :: Scientific/Engineering :: Artificial Intelligence",
        "Framework :: Robot Framework",
    ],
)
