"""dse: composing diffusion policies for few-shot movement learning (Diffusion Score Equilibrium).

The C++ library dse on NumPy arrays. Trajectories are float64 arrays shaped (count, horizon, dof) in
radians; errors are exceptions derived from dse.Error carrying the C++ message.

    import dse
    chain = dse.Chain.fr3()                              # or dse.Chain.from_urdf("robot.urdf")
    demos = dse.generate_demonstrations(chain, "SpiralX", 5, seed=1)
    gamma = dse.median_heuristic_gamma(chain, demos.trajectories)
    dse.mmd_fk(chain, samples, demos.trajectories, gamma)

Policies (dse.Policy, dse.ComposedPolicy; dse.DitPolicy over the DiT) load, save and sample;
dse.train_policy trains one; dse.ComposedMmdObjective and dse.search_weights find composition
weights (DSE: priors + a few-shot policy; vanilla composition: the priors). dse.torch_modules holds
the equivalent torch.nn.Modules (MLP and DiT) and dse.export_torch / dse.import_torch move policies
to and from PyTorch as a state_dict .npz; dse.export_onnx writes a policy or a composition as an
ONNX graph, the network or the whole sampler unrolled (docs/onnx.md). dse.read_episodes reads
demonstrations from robomimic HDF5 files and Diffusion Policy zarr replay buffers, resampled to a
policy's horizon. dse.write_view writes the 3-D viewer page of groups of trajectories: one HTML file
that opens from the file system.
"""

from ._dse import (  # noqa: F401  (the public API, re-exported)
    __version__,
    Error,
    InvalidArgument,
    DimensionMismatch,
    ParseError,
    IoError,
    NumericalError,
    Chain,
    ControlPoint,
    fr3_urdf_path,
    fr3_ready_pose,
    mmd_fk,
    median_squared_distance,
    median_heuristic_gamma,
    PermutationTestResult,
    permutation_test,
    MmdFk,
    Normalizer,
    TemporalBasis,
    BetaSchedule,
    TrajectoryDataset,
    generate_demonstrations,
    DenoisingStep,
    SamplingPlan,
    sampling_plan,
    NoiseTape,
    Policy,
    DitPolicy,
    ComposedPolicy,
    TrainingProgress,
    TrainingOptions,
    fit_training_basis,
    train_policy,
    ComposedMmdObjective,
    WeightSearchProgress,
    WeightSearchStart,
    WeightSearchResult,
    weight_search_starts,
    search_weights,
    write_view,
)
from .progress import progress_bar  # noqa: F401
from .composition import compose, search_composition  # noqa: F401
from .torch_interop import export_torch, import_torch  # noqa: F401
from .onnx_export import export_onnx  # noqa: F401  (onnx itself is imported by the call)
from .episodes import Episodes, read_episodes, resample as resample_episode  # noqa: F401

load_policy = Policy.load
load_composed_policy = ComposedPolicy.load
