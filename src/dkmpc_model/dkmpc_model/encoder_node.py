"""ROS glue for the model: `ros2 run dkmpc_model encoder --ros-args -p model:=MODEL.npz`.

Serves /dkmpc/encode (dkmpc_msgs/srv/Encode: tip points -> latent states) and /dkmpc/decode
(dkmpc_msgs/srv/Decode: latent states -> tip points) for batches, with the numpy model
(dkmpc_model.models.koopman_model). Publishes the model's identity latched (transient-local, reliable,
depth 1) on /dkmpc/model_info as a std_msgs/String holding JSON:
    {"model_id", "kind", "n_x", "n_u", "n_z", "history", "n_tip", "path", "format_version", "dt",
     "metrics": {"steps", "one_step_rmse_mm", "n_step_rmse_mm"},
     "tip_range_m": {"lo": [x, y, z], "hi": [x, y, z]}, "loaded": true, "error": ""}
so other nodes can check they use the same model. tip_range_m is the training range of the
current tip, the range the model normalises it with (n_tip values: 2 for a planar model; for a
model with history the first n_tip coordinates of the state): a path outside it asks the model
to extrapolate. For a model with history D (state = the
tip now and D earlier samples), Encode takes groups of D + 1 points, newest first, one group
per latent state, and Decode returns D + 1 points per latent state (history.StateSpec groups them,
the state definition training and the controller use). A request with NaN/inf values, a wrong
latent_dim or a ragged latent array gets success = false and a message saying why; the node keeps
serving. The `model` parameter is required, and a model that does not load ends the node at start
(one line, exit 2): an encoder never runs without a model. Setting `model` at run time loads the
new file (rejected, keeping the old model, if it fails to load).
"""
import json
import sys
from dataclasses import dataclass

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import String

from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_common.settings import SettingsError, param
from dkmpc_model.models.koopman_model import load_model
from dkmpc_model.models.model_file import ModelFileError
from dkmpc_model.models.state import StateSpec
from dkmpc_msgs.srv import Decode, Encode
from dkmpc_ros import qos
from dkmpc_ros.node_main import run_node
from dkmpc_ros.params import declare_settings


@dataclass
class EncoderSettings:
    model: str = param(None, 'model file (.npz) written by `train` (-p model:=PATH); setting it at run time '
                       'loads the new file (refused, keeping the old model, if it fails to load)', type='string',
                       required=True, read_only=False)
    encode_service: str = param(topics.ENCODE, 'name of the Encode service')
    decode_service: str = param(topics.DECODE, 'name of the Decode service')
    info_topic: str = param(topics.MODEL_INFO, 'latched std_msgs/String JSON with the model id and dims')
    max_batch: int = param(100000, 'largest batch (points or latent rows) served per request', lo=1,
                           hi=10_000_000, read_only=False)


def open_model(path):
    """The model at ``path``, or ModelFileError (also for an empty path or a tip the services cannot carry)."""
    if not path:
        raise ModelFileError('an empty model path')
    model = load_model(path)
    if model.n_tip not in (2, 3):
        raise ModelFileError(f'model {model.model_id} has a {model.n_tip}-D tip; the services carry 2-D '
                            'or 3-D points')
    return model


def tip_range(model):
    """The training range of the current tip, in m: what the model normalises it with."""
    sx = model.x_scaler
    return {'lo': model.tip_of(sx.lo).tolist(), 'hi': model.tip_of(sx.hi).tolist()}


def first_bad_row(A):
    bad = ~np.isfinite(A).all(axis=-1)
    return int(np.flatnonzero(bad)[0]) if bad.any() else None


class EncoderNode(Node):
    def __init__(self):
        super().__init__('encoder')
        s = self.s = declare_settings(self, EncoderSettings)     # no model given: exit 2
        try:
            self.use(open_model(s.model), s.model)
        except ModelFileError as e:        # nor one that does not load: never serve without a model
            raise SettingsError(f'encoder: model {s.model} does not load: {e}') from None
        self.info_pub = self.create_publisher(String, s.info_topic, qos.LATCHED)
        self.create_service(Encode, s.encode_service, self.on_encode)
        self.create_service(Decode, s.decode_service, self.on_decode)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.publish_info()

    def use(self, model, path):
        self.model, self.path = model, path
        self.spec = StateSpec.of(model)       # how points and rows make up the model's state
        self.get_logger().info(f'loaded {model.kind} model {model.model_id} from {path}: '
                               f'n_x={model.n_x}, n_u={model.n_u}, n_z={model.n_z}')

    def on_set_parameters(self, params):
        for prm in params:
            if prm.name == 'model':
                try:
                    model = open_model(prm.value)
                except ModelFileError as e:              # the old model stays
                    self.get_logger().error(f'model {prm.value!r} refused: {e}')
                    return SetParametersResult(successful=False, reason=str(e))
                self.use(model, prm.value)
                self.publish_info()
        return SetParametersResult(successful=True)      # read-only ones are refused by rclpy

    def info(self):
        m = self.model
        metrics = m.metadata.get('metrics') or {}
        # 'loaded' and 'error' stay for readers of older messages: a running encoder has a model
        return {'loaded': True, 'error': '', 'model_id': m.model_id, 'kind': m.kind, 'n_x': m.n_x,
                'n_u': m.n_u, 'n_z': m.n_z, 'history': m.history, 'n_tip': m.n_tip, 'path': self.path,
                'input_history': m.input_history, 'n_pressure': m.n_pressure,
                'pressure_topic': m.metadata.get('pressure_topic', ''), 'state_layout': self.spec.layout(),
                'format_version': m.metadata.get('format_version'), 'dt': m.metadata.get('dt'),
                'metrics': {k: metrics[k] for k in ('steps', 'one_step_rmse_mm', 'n_step_rmse_mm')
                            if k in metrics}, 'tip_range_m': tip_range(m)}

    def publish_info(self):
        if hasattr(self, 'info_pub'):
            self.info_pub.publish(String(data=json.dumps(self.info())))

    def _refuse(self, response, why):
        response.success, response.message = False, why
        response.model_id = self.model.model_id
        return response

    def _batch_ok(self, n, response):
        limit = self.get_parameter('max_batch').value
        if n > limit:
            self._refuse(response, f'batch of {n} is above max_batch = {limit}')
            return False
        return True

    def on_encode(self, request, response):
        m, who = self.model, f'model {self.model.model_id}'
        if len(request.states):                                   # full states, row-major
            try:
                X = self.spec.rows(request.states, who)
            except ValueError as e:
                return self._refuse(response, str(e))
            if not self._batch_ok(len(X), response):
                return response
            return self._encoded(X, response)
        if not self._batch_ok(len(request.points), response):
            return response
        try:                                                      # a planar model ignores z
            X = self.spec.states_of_tips(cv.points_to_array(request.points)[:, :m.n_tip], who)
        except ValueError as e:
            return self._refuse(response, str(e))
        return self._encoded(X, response)

    def _encoded(self, X, response):
        bad = first_bad_row(X)
        if bad is not None:
            return self._refuse(response, f'point {bad} is not finite: {X[bad].tolist()}')
        Z = self.model.encode(X) if len(X) else np.zeros((0, self.model.n_z))
        if not np.isfinite(Z).all():
            return self._refuse(response, 'the latent states are not finite (points far out of range)')
        response.success, response.message = True, ''
        response.latent = Z.ravel().tolist()
        response.latent_dim = self.model.n_z
        response.model_id = self.model.model_id
        return response

    def on_decode(self, request, response):
        n_z = self.model.n_z
        if request.latent_dim != n_z:
            return self._refuse(response, f'latent_dim = {request.latent_dim}, but model '
                                          f'{self.model.model_id} has n_z = {n_z}')
        Z = np.asarray(request.latent, dtype=np.float64)
        if Z.size % n_z:
            return self._refuse(response, f'{Z.size} latent values are not whole rows of {n_z}')
        Z = Z.reshape(-1, n_z)
        if not self._batch_ok(len(Z), response):
            return response
        bad = first_bad_row(Z)
        if bad is not None:
            return self._refuse(response, f'latent row {bad} is not finite')
        X = self.model.decode(Z) if len(Z) else np.zeros((0, self.model.n_x))
        response.success, response.message = True, ''
        if not np.isfinite(X).all():
            return self._refuse(response, 'the decoded points are not finite (latent far out of range)')
        response.states = X.ravel().tolist()
        response.state_dim = self.model.n_x
        X = self.spec.tips_of(X)                                     # with history D + 1 per state
        if X.shape[1] == 2:                                          # planar: z = 0
            X = np.hstack([X, np.zeros((len(X), 1))])
        response.points = cv.array_to_points(X) if len(X) else []
        response.model_id = self.model.model_id
        return response


# what --help says, for users (the module docstring above is for developers)
HELP = """Serves a trained model: dkmpc/encode (tip points -> latent states) and dkmpc/decode (latent
states -> tip points), and publishes its identity (model id, dimensions, training range) latched
on dkmpc/model_info, so that the mpc and the reference can check they use the same model.
-p model:=FILE.npz is required.
"""


def main(args=None):
    return run_node('ros2 run dkmpc_model encoder', EncoderNode, [EncoderSettings], HELP, args)


if __name__ == '__main__':
    sys.exit(main())
