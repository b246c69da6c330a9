from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class AutoresetMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    AUTORESET_SAME_STEP: _ClassVar[AutoresetMode]
    AUTORESET_DISABLED: _ClassVar[AutoresetMode]
AUTORESET_SAME_STEP: AutoresetMode
AUTORESET_DISABLED: AutoresetMode

class Building(_message.Message):
    __slots__ = ("x0", "y0", "x1", "y1", "height")
    X0_FIELD_NUMBER: _ClassVar[int]
    Y0_FIELD_NUMBER: _ClassVar[int]
    X1_FIELD_NUMBER: _ClassVar[int]
    Y1_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    x0: float
    y0: float
    x1: float
    y1: float
    height: float
    def __init__(self, x0: _Optional[float] = ..., y0: _Optional[float] = ..., x1: _Optional[float] = ..., y1: _Optional[float] = ..., height: _Optional[float] = ...) -> None: ...

class Point(_message.Message):
    __slots__ = ("x", "y")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ...) -> None: ...

class ExplicitMap(_message.Message):
    __slots__ = ("buildings", "nodes")
    BUILDINGS_FIELD_NUMBER: _ClassVar[int]
    NODES_FIELD_NUMBER: _ClassVar[int]
    buildings: _containers.RepeatedCompositeFieldContainer[Building]
    nodes: _containers.RepeatedCompositeFieldContainer[Point]
    def __init__(self, buildings: _Optional[_Iterable[_Union[Building, _Mapping]]] = ..., nodes: _Optional[_Iterable[_Union[Point, _Mapping]]] = ...) -> None: ...

class Propulsion(_message.Message):
    __slots__ = ("blade_power", "induced_power", "tip_speed", "mean_induced_velocity", "fuselage_drag_ratio", "rotor_solidity", "air_density", "rotor_disc_area", "weight")
    BLADE_POWER_FIELD_NUMBER: _ClassVar[int]
    INDUCED_POWER_FIELD_NUMBER: _ClassVar[int]
    TIP_SPEED_FIELD_NUMBER: _ClassVar[int]
    MEAN_INDUCED_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    FUSELAGE_DRAG_RATIO_FIELD_NUMBER: _ClassVar[int]
    ROTOR_SOLIDITY_FIELD_NUMBER: _ClassVar[int]
    AIR_DENSITY_FIELD_NUMBER: _ClassVar[int]
    ROTOR_DISC_AREA_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_FIELD_NUMBER: _ClassVar[int]
    blade_power: float
    induced_power: float
    tip_speed: float
    mean_induced_velocity: float
    fuselage_drag_ratio: float
    rotor_solidity: float
    air_density: float
    rotor_disc_area: float
    weight: float
    def __init__(self, blade_power: _Optional[float] = ..., induced_power: _Optional[float] = ..., tip_speed: _Optional[float] = ..., mean_induced_velocity: _Optional[float] = ..., fuselage_drag_ratio: _Optional[float] = ..., rotor_solidity: _Optional[float] = ..., air_density: _Optional[float] = ..., rotor_disc_area: _Optional[float] = ..., weight: _Optional[float] = ...) -> None: ...

class Scenario(_message.Message):
    __slots__ = ("area_side", "built_up_ratio", "buildings_per_km2", "height_scale", "height_min", "height_max", "altitude", "num_nodes", "scenario_seed", "explicit_map", "carrier_frequency", "eta_los", "eta_nlos", "rician_k_db", "tx_power_dbm", "noise_power_dbm", "snr_threshold_db", "max_served_per_step", "bandwidth", "file_size_bits", "rate_guard", "flight_time", "propulsion", "max_speed", "kappa_cov", "kappa_dis", "boundary_penalty", "max_steps", "reward_shaping", "num_uavs", "min_separation", "altitude_control", "altitude_min", "altitude_max", "climb_rate")
    AREA_SIDE_FIELD_NUMBER: _ClassVar[int]
    BUILT_UP_RATIO_FIELD_NUMBER: _ClassVar[int]
    BUILDINGS_PER_KM2_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_SCALE_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_MIN_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_MAX_FIELD_NUMBER: _ClassVar[int]
    ALTITUDE_FIELD_NUMBER: _ClassVar[int]
    NUM_NODES_FIELD_NUMBER: _ClassVar[int]
    SCENARIO_SEED_FIELD_NUMBER: _ClassVar[int]
    EXPLICIT_MAP_FIELD_NUMBER: _ClassVar[int]
    CARRIER_FREQUENCY_FIELD_NUMBER: _ClassVar[int]
    ETA_LOS_FIELD_NUMBER: _ClassVar[int]
    ETA_NLOS_FIELD_NUMBER: _ClassVar[int]
    RICIAN_K_DB_FIELD_NUMBER: _ClassVar[int]
    TX_POWER_DBM_FIELD_NUMBER: _ClassVar[int]
    NOISE_POWER_DBM_FIELD_NUMBER: _ClassVar[int]
    SNR_THRESHOLD_DB_FIELD_NUMBER: _ClassVar[int]
    MAX_SERVED_PER_STEP_FIELD_NUMBER: _ClassVar[int]
    BANDWIDTH_FIELD_NUMBER: _ClassVar[int]
    FILE_SIZE_BITS_FIELD_NUMBER: _ClassVar[int]
    RATE_GUARD_FIELD_NUMBER: _ClassVar[int]
    FLIGHT_TIME_FIELD_NUMBER: _ClassVar[int]
    PROPULSION_FIELD_NUMBER: _ClassVar[int]
    MAX_SPEED_FIELD_NUMBER: _ClassVar[int]
    KAPPA_COV_FIELD_NUMBER: _ClassVar[int]
    KAPPA_DIS_FIELD_NUMBER: _ClassVar[int]
    BOUNDARY_PENALTY_FIELD_NUMBER: _ClassVar[int]
    MAX_STEPS_FIELD_NUMBER: _ClassVar[int]
    REWARD_SHAPING_FIELD_NUMBER: _ClassVar[int]
    NUM_UAVS_FIELD_NUMBER: _ClassVar[int]
    MIN_SEPARATION_FIELD_NUMBER: _ClassVar[int]
    ALTITUDE_CONTROL_FIELD_NUMBER: _ClassVar[int]
    ALTITUDE_MIN_FIELD_NUMBER: _ClassVar[int]
    ALTITUDE_MAX_FIELD_NUMBER: _ClassVar[int]
    CLIMB_RATE_FIELD_NUMBER: _ClassVar[int]
    area_side: float
    built_up_ratio: float
    buildings_per_km2: float
    height_scale: float
    height_min: float
    height_max: float
    altitude: float
    num_nodes: int
    scenario_seed: int
    explicit_map: ExplicitMap
    carrier_frequency: float
    eta_los: float
    eta_nlos: float
    rician_k_db: float
    tx_power_dbm: float
    noise_power_dbm: float
    snr_threshold_db: float
    max_served_per_step: int
    bandwidth: float
    file_size_bits: float
    rate_guard: float
    flight_time: float
    propulsion: Propulsion
    max_speed: float
    kappa_cov: float
    kappa_dis: float
    boundary_penalty: float
    max_steps: int
    reward_shaping: bool
    num_uavs: int
    min_separation: float
    altitude_control: bool
    altitude_min: float
    altitude_max: float
    climb_rate: float
    def __init__(self, area_side: _Optional[float] = ..., built_up_ratio: _Optional[float] = ..., buildings_per_km2: _Optional[float] = ..., height_scale: _Optional[float] = ..., height_min: _Optional[float] = ..., height_max: _Optional[float] = ..., altitude: _Optional[float] = ..., num_nodes: _Optional[int] = ..., scenario_seed: _Optional[int] = ..., explicit_map: _Optional[_Union[ExplicitMap, _Mapping]] = ..., carrier_frequency: _Optional[float] = ..., eta_los: _Optional[float] = ..., eta_nlos: _Optional[float] = ..., rician_k_db: _Optional[float] = ..., tx_power_dbm: _Optional[float] = ..., noise_power_dbm: _Optional[float] = ..., snr_threshold_db: _Optional[float] = ..., max_served_per_step: _Optional[int] = ..., bandwidth: _Optional[float] = ..., file_size_bits: _Optional[float] = ..., rate_guard: _Optional[float] = ..., flight_time: _Optional[float] = ..., propulsion: _Optional[_Union[Propulsion, _Mapping]] = ..., max_speed: _Optional[float] = ..., kappa_cov: _Optional[float] = ..., kappa_dis: _Optional[float] = ..., boundary_penalty: _Optional[float] = ..., max_steps: _Optional[int] = ..., reward_shaping: _Optional[bool] = ..., num_uavs: _Optional[int] = ..., min_separation: _Optional[float] = ..., altitude_control: _Optional[bool] = ..., altitude_min: _Optional[float] = ..., altitude_max: _Optional[float] = ..., climb_rate: _Optional[float] = ...) -> None: ...

class ObservationField(_message.Message):
    __slots__ = ("name", "low", "high")
    NAME_FIELD_NUMBER: _ClassVar[int]
    LOW_FIELD_NUMBER: _ClassVar[int]
    HIGH_FIELD_NUMBER: _ClassVar[int]
    name: str
    low: float
    high: float
    def __init__(self, name: _Optional[str] = ..., low: _Optional[float] = ..., high: _Optional[float] = ...) -> None: ...

class EnvSpec(_message.Message):
    __slots__ = ("protocol_version", "num_nodes", "max_steps", "num_lanes", "obs_dim", "observation", "action_low", "action_high", "autoreset", "autoreset_rule", "num_uavs", "altitude_control", "action_dim", "action_names")
    PROTOCOL_VERSION_FIELD_NUMBER: _ClassVar[int]
    NUM_NODES_FIELD_NUMBER: _ClassVar[int]
    MAX_STEPS_FIELD_NUMBER: _ClassVar[int]
    NUM_LANES_FIELD_NUMBER: _ClassVar[int]
    OBS_DIM_FIELD_NUMBER: _ClassVar[int]
    OBSERVATION_FIELD_NUMBER: _ClassVar[int]
    ACTION_LOW_FIELD_NUMBER: _ClassVar[int]
    ACTION_HIGH_FIELD_NUMBER: _ClassVar[int]
    AUTORESET_FIELD_NUMBER: _ClassVar[int]
    AUTORESET_RULE_FIELD_NUMBER: _ClassVar[int]
    NUM_UAVS_FIELD_NUMBER: _ClassVar[int]
    ALTITUDE_CONTROL_FIELD_NUMBER: _ClassVar[int]
    ACTION_DIM_FIELD_NUMBER: _ClassVar[int]
    ACTION_NAMES_FIELD_NUMBER: _ClassVar[int]
    protocol_version: int
    num_nodes: int
    max_steps: int
    num_lanes: int
    obs_dim: int
    observation: _containers.RepeatedCompositeFieldContainer[ObservationField]
    action_low: _containers.RepeatedScalarFieldContainer[float]
    action_high: _containers.RepeatedScalarFieldContainer[float]
    autoreset: AutoresetMode
    autoreset_rule: str
    num_uavs: int
    altitude_control: bool
    action_dim: int
    action_names: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, protocol_version: _Optional[int] = ..., num_nodes: _Optional[int] = ..., max_steps: _Optional[int] = ..., num_lanes: _Optional[int] = ..., obs_dim: _Optional[int] = ..., observation: _Optional[_Iterable[_Union[ObservationField, _Mapping]]] = ..., action_low: _Optional[_Iterable[float]] = ..., action_high: _Optional[_Iterable[float]] = ..., autoreset: _Optional[_Union[AutoresetMode, str]] = ..., autoreset_rule: _Optional[str] = ..., num_uavs: _Optional[int] = ..., altitude_control: _Optional[bool] = ..., action_dim: _Optional[int] = ..., action_names: _Optional[_Iterable[str]] = ...) -> None: ...

class CreateGroupRequest(_message.Message):
    __slots__ = ("scenario", "num_lanes", "autoreset")
    SCENARIO_FIELD_NUMBER: _ClassVar[int]
    NUM_LANES_FIELD_NUMBER: _ClassVar[int]
    AUTORESET_FIELD_NUMBER: _ClassVar[int]
    scenario: Scenario
    num_lanes: int
    autoreset: AutoresetMode
    def __init__(self, scenario: _Optional[_Union[Scenario, _Mapping]] = ..., num_lanes: _Optional[int] = ..., autoreset: _Optional[_Union[AutoresetMode, str]] = ...) -> None: ...

class CreateGroupResponse(_message.Message):
    __slots__ = ("group_id", "spec", "estimated_bytes")
    GROUP_ID_FIELD_NUMBER: _ClassVar[int]
    SPEC_FIELD_NUMBER: _ClassVar[int]
    ESTIMATED_BYTES_FIELD_NUMBER: _ClassVar[int]
    group_id: int
    spec: EnvSpec
    estimated_bytes: int
    def __init__(self, group_id: _Optional[int] = ..., spec: _Optional[_Union[EnvSpec, _Mapping]] = ..., estimated_bytes: _Optional[int] = ...) -> None: ...

class ResetRequest(_message.Message):
    __slots__ = ("group_id", "lanes", "seeds", "want_info")
    GROUP_ID_FIELD_NUMBER: _ClassVar[int]
    LANES_FIELD_NUMBER: _ClassVar[int]
    SEEDS_FIELD_NUMBER: _ClassVar[int]
    WANT_INFO_FIELD_NUMBER: _ClassVar[int]
    group_id: int
    lanes: _containers.RepeatedScalarFieldContainer[int]
    seeds: _containers.RepeatedScalarFieldContainer[int]
    want_info: bool
    def __init__(self, group_id: _Optional[int] = ..., lanes: _Optional[_Iterable[int]] = ..., seeds: _Optional[_Iterable[int]] = ..., want_info: _Optional[bool] = ...) -> None: ...

class ResetResponse(_message.Message):
    __slots__ = ("obs", "infos")
    OBS_FIELD_NUMBER: _ClassVar[int]
    INFOS_FIELD_NUMBER: _ClassVar[int]
    obs: bytes
    infos: _containers.RepeatedCompositeFieldContainer[StepInfo]
    def __init__(self, obs: _Optional[bytes] = ..., infos: _Optional[_Iterable[_Union[StepInfo, _Mapping]]] = ...) -> None: ...

class StepRequest(_message.Message):
    __slots__ = ("group_id", "actions", "want_info", "lanes")
    GROUP_ID_FIELD_NUMBER: _ClassVar[int]
    ACTIONS_FIELD_NUMBER: _ClassVar[int]
    WANT_INFO_FIELD_NUMBER: _ClassVar[int]
    LANES_FIELD_NUMBER: _ClassVar[int]
    group_id: int
    actions: _containers.RepeatedScalarFieldContainer[float]
    want_info: bool
    lanes: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, group_id: _Optional[int] = ..., actions: _Optional[_Iterable[float]] = ..., want_info: _Optional[bool] = ..., lanes: _Optional[_Iterable[int]] = ...) -> None: ...

class EpisodeEnd(_message.Message):
    __slots__ = ("lane", "final_obs", "metrics", "seed", "next_seed", "final_info")
    LANE_FIELD_NUMBER: _ClassVar[int]
    FINAL_OBS_FIELD_NUMBER: _ClassVar[int]
    METRICS_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    NEXT_SEED_FIELD_NUMBER: _ClassVar[int]
    FINAL_INFO_FIELD_NUMBER: _ClassVar[int]
    lane: int
    final_obs: bytes
    metrics: EpisodeMetrics
    seed: int
    next_seed: int
    final_info: StepInfo
    def __init__(self, lane: _Optional[int] = ..., final_obs: _Optional[bytes] = ..., metrics: _Optional[_Union[EpisodeMetrics, _Mapping]] = ..., seed: _Optional[int] = ..., next_seed: _Optional[int] = ..., final_info: _Optional[_Union[StepInfo, _Mapping]] = ...) -> None: ...

class StepResponse(_message.Message):
    __slots__ = ("obs", "rewards", "terminated", "truncated", "finished", "infos")
    OBS_FIELD_NUMBER: _ClassVar[int]
    REWARDS_FIELD_NUMBER: _ClassVar[int]
    TERMINATED_FIELD_NUMBER: _ClassVar[int]
    TRUNCATED_FIELD_NUMBER: _ClassVar[int]
    FINISHED_FIELD_NUMBER: _ClassVar[int]
    INFOS_FIELD_NUMBER: _ClassVar[int]
    obs: bytes
    rewards: _containers.RepeatedScalarFieldContainer[float]
    terminated: _containers.RepeatedScalarFieldContainer[bool]
    truncated: _containers.RepeatedScalarFieldContainer[bool]
    finished: _containers.RepeatedCompositeFieldContainer[EpisodeEnd]
    infos: _containers.RepeatedCompositeFieldContainer[StepInfo]
    def __init__(self, obs: _Optional[bytes] = ..., rewards: _Optional[_Iterable[float]] = ..., terminated: _Optional[_Iterable[bool]] = ..., truncated: _Optional[_Iterable[bool]] = ..., finished: _Optional[_Iterable[_Union[EpisodeEnd, _Mapping]]] = ..., infos: _Optional[_Iterable[_Union[StepInfo, _Mapping]]] = ...) -> None: ...

class StepInfo(_message.Message):
    __slots__ = ("x", "y", "pheromone", "snr_db", "los", "served_now", "hover_time", "step_time", "step_energy", "boundary_violation", "elapsed_time", "energy", "steps", "served_total", "uavs")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    PHEROMONE_FIELD_NUMBER: _ClassVar[int]
    SNR_DB_FIELD_NUMBER: _ClassVar[int]
    LOS_FIELD_NUMBER: _ClassVar[int]
    SERVED_NOW_FIELD_NUMBER: _ClassVar[int]
    HOVER_TIME_FIELD_NUMBER: _ClassVar[int]
    STEP_TIME_FIELD_NUMBER: _ClassVar[int]
    STEP_ENERGY_FIELD_NUMBER: _ClassVar[int]
    BOUNDARY_VIOLATION_FIELD_NUMBER: _ClassVar[int]
    ELAPSED_TIME_FIELD_NUMBER: _ClassVar[int]
    ENERGY_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    SERVED_TOTAL_FIELD_NUMBER: _ClassVar[int]
    UAVS_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    pheromone: float
    snr_db: _containers.RepeatedScalarFieldContainer[float]
    los: _containers.RepeatedScalarFieldContainer[bool]
    served_now: _containers.RepeatedScalarFieldContainer[int]
    hover_time: float
    step_time: float
    step_energy: float
    boundary_violation: bool
    elapsed_time: float
    energy: float
    steps: int
    served_total: int
    uavs: _containers.RepeatedCompositeFieldContainer[UavInfo]
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., pheromone: _Optional[float] = ..., snr_db: _Optional[_Iterable[float]] = ..., los: _Optional[_Iterable[bool]] = ..., served_now: _Optional[_Iterable[int]] = ..., hover_time: _Optional[float] = ..., step_time: _Optional[float] = ..., step_energy: _Optional[float] = ..., boundary_violation: _Optional[bool] = ..., elapsed_time: _Optional[float] = ..., energy: _Optional[float] = ..., steps: _Optional[int] = ..., served_total: _Optional[int] = ..., uavs: _Optional[_Iterable[_Union[UavInfo, _Mapping]]] = ...) -> None: ...

class UavInfo(_message.Message):
    __slots__ = ("x", "y", "altitude", "hover_time", "step_energy", "energy", "served_now", "boundary_violation", "pheromone", "credit")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    ALTITUDE_FIELD_NUMBER: _ClassVar[int]
    HOVER_TIME_FIELD_NUMBER: _ClassVar[int]
    STEP_ENERGY_FIELD_NUMBER: _ClassVar[int]
    ENERGY_FIELD_NUMBER: _ClassVar[int]
    SERVED_NOW_FIELD_NUMBER: _ClassVar[int]
    BOUNDARY_VIOLATION_FIELD_NUMBER: _ClassVar[int]
    PHEROMONE_FIELD_NUMBER: _ClassVar[int]
    CREDIT_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    altitude: float
    hover_time: float
    step_energy: float
    energy: float
    served_now: _containers.RepeatedScalarFieldContainer[int]
    boundary_violation: bool
    pheromone: float
    credit: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., altitude: _Optional[float] = ..., hover_time: _Optional[float] = ..., step_energy: _Optional[float] = ..., energy: _Optional[float] = ..., served_now: _Optional[_Iterable[int]] = ..., boundary_violation: _Optional[bool] = ..., pheromone: _Optional[float] = ..., credit: _Optional[float] = ...) -> None: ...

class EpisodeMetrics(_message.Message):
    __slots__ = ("completed", "steps", "completion_time", "flight_energy", "path_length", "boundary_violations", "los_service_ratio", "episode_return", "served")
    COMPLETED_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    COMPLETION_TIME_FIELD_NUMBER: _ClassVar[int]
    FLIGHT_ENERGY_FIELD_NUMBER: _ClassVar[int]
    PATH_LENGTH_FIELD_NUMBER: _ClassVar[int]
    BOUNDARY_VIOLATIONS_FIELD_NUMBER: _ClassVar[int]
    LOS_SERVICE_RATIO_FIELD_NUMBER: _ClassVar[int]
    EPISODE_RETURN_FIELD_NUMBER: _ClassVar[int]
    SERVED_FIELD_NUMBER: _ClassVar[int]
    completed: bool
    steps: int
    completion_time: float
    flight_energy: float
    path_length: float
    boundary_violations: int
    los_service_ratio: float
    episode_return: float
    served: int
    def __init__(self, completed: _Optional[bool] = ..., steps: _Optional[int] = ..., completion_time: _Optional[float] = ..., flight_energy: _Optional[float] = ..., path_length: _Optional[float] = ..., boundary_violations: _Optional[int] = ..., los_service_ratio: _Optional[float] = ..., episode_return: _Optional[float] = ..., served: _Optional[int] = ...) -> None: ...

class DescribeRequest(_message.Message):
    __slots__ = ("group_id",)
    GROUP_ID_FIELD_NUMBER: _ClassVar[int]
    group_id: int
    def __init__(self, group_id: _Optional[int] = ...) -> None: ...

class DescribeResponse(_message.Message):
    __slots__ = ("spec", "scenario", "buildings", "nodes", "coverage_radius", "lanes", "estimated_bytes")
    SPEC_FIELD_NUMBER: _ClassVar[int]
    SCENARIO_FIELD_NUMBER: _ClassVar[int]
    BUILDINGS_FIELD_NUMBER: _ClassVar[int]
    NODES_FIELD_NUMBER: _ClassVar[int]
    COVERAGE_RADIUS_FIELD_NUMBER: _ClassVar[int]
    LANES_FIELD_NUMBER: _ClassVar[int]
    ESTIMATED_BYTES_FIELD_NUMBER: _ClassVar[int]
    spec: EnvSpec
    scenario: Scenario
    buildings: _containers.RepeatedCompositeFieldContainer[Building]
    nodes: _containers.RepeatedCompositeFieldContainer[Point]
    coverage_radius: float
    lanes: _containers.RepeatedCompositeFieldContainer[LaneState]
    estimated_bytes: int
    def __init__(self, spec: _Optional[_Union[EnvSpec, _Mapping]] = ..., scenario: _Optional[_Union[Scenario, _Mapping]] = ..., buildings: _Optional[_Iterable[_Union[Building, _Mapping]]] = ..., nodes: _Optional[_Iterable[_Union[Point, _Mapping]]] = ..., coverage_radius: _Optional[float] = ..., lanes: _Optional[_Iterable[_Union[LaneState, _Mapping]]] = ..., estimated_bytes: _Optional[int] = ...) -> None: ...

class LaneState(_message.Message):
    __slots__ = ("active", "x", "y", "steps", "seed", "uavs")
    ACTIVE_FIELD_NUMBER: _ClassVar[int]
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    UAVS_FIELD_NUMBER: _ClassVar[int]
    active: bool
    x: float
    y: float
    steps: int
    seed: int
    uavs: _containers.RepeatedCompositeFieldContainer[UavPosition]
    def __init__(self, active: _Optional[bool] = ..., x: _Optional[float] = ..., y: _Optional[float] = ..., steps: _Optional[int] = ..., seed: _Optional[int] = ..., uavs: _Optional[_Iterable[_Union[UavPosition, _Mapping]]] = ...) -> None: ...

class UavPosition(_message.Message):
    __slots__ = ("x", "y", "altitude")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    ALTITUDE_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    altitude: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., altitude: _Optional[float] = ...) -> None: ...

class CloseRequest(_message.Message):
    __slots__ = ("group_id",)
    GROUP_ID_FIELD_NUMBER: _ClassVar[int]
    group_id: int
    def __init__(self, group_id: _Optional[int] = ...) -> None: ...

class CloseResponse(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class Ping(_message.Message):
    __slots__ = ("payload",)
    PAYLOAD_FIELD_NUMBER: _ClassVar[int]
    payload: bytes
    def __init__(self, payload: _Optional[bytes] = ...) -> None: ...

class Pong(_message.Message):
    __slots__ = ("payload",)
    PAYLOAD_FIELD_NUMBER: _ClassVar[int]
    payload: bytes
    def __init__(self, payload: _Optional[bytes] = ...) -> None: ...

class SessionRequest(_message.Message):
    __slots__ = ("id", "create_group", "reset", "step", "describe", "close", "ping")
    ID_FIELD_NUMBER: _ClassVar[int]
    CREATE_GROUP_FIELD_NUMBER: _ClassVar[int]
    RESET_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    DESCRIBE_FIELD_NUMBER: _ClassVar[int]
    CLOSE_FIELD_NUMBER: _ClassVar[int]
    PING_FIELD_NUMBER: _ClassVar[int]
    id: int
    create_group: CreateGroupRequest
    reset: ResetRequest
    step: StepRequest
    describe: DescribeRequest
    close: CloseRequest
    ping: Ping
    def __init__(self, id: _Optional[int] = ..., create_group: _Optional[_Union[CreateGroupRequest, _Mapping]] = ..., reset: _Optional[_Union[ResetRequest, _Mapping]] = ..., step: _Optional[_Union[StepRequest, _Mapping]] = ..., describe: _Optional[_Union[DescribeRequest, _Mapping]] = ..., close: _Optional[_Union[CloseRequest, _Mapping]] = ..., ping: _Optional[_Union[Ping, _Mapping]] = ...) -> None: ...

class Error(_message.Message):
    __slots__ = ("code", "message")
    CODE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    code: int
    message: str
    def __init__(self, code: _Optional[int] = ..., message: _Optional[str] = ...) -> None: ...

class SessionResponse(_message.Message):
    __slots__ = ("id", "create_group", "reset", "step", "describe", "close", "pong", "error")
    ID_FIELD_NUMBER: _ClassVar[int]
    CREATE_GROUP_FIELD_NUMBER: _ClassVar[int]
    RESET_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    DESCRIBE_FIELD_NUMBER: _ClassVar[int]
    CLOSE_FIELD_NUMBER: _ClassVar[int]
    PONG_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    id: int
    create_group: CreateGroupResponse
    reset: ResetResponse
    step: StepResponse
    describe: DescribeResponse
    close: CloseResponse
    pong: Pong
    error: Error
    def __init__(self, id: _Optional[int] = ..., create_group: _Optional[_Union[CreateGroupResponse, _Mapping]] = ..., reset: _Optional[_Union[ResetResponse, _Mapping]] = ..., step: _Optional[_Union[StepResponse, _Mapping]] = ..., describe: _Optional[_Union[DescribeResponse, _Mapping]] = ..., close: _Optional[_Union[CloseResponse, _Mapping]] = ..., pong: _Optional[_Union[Pong, _Mapping]] = ..., error: _Optional[_Union[Error, _Mapping]] = ...) -> None: ...
