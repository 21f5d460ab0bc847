"""The mock backend: a simulated table behind MockRobot, MockCamera and MockGripper (dry runs, tests)."""

from robot_app.backends.mock.config import MockBoardConfig, MockConfig, MockFault
from robot_app.backends.mock.devices import MockCamera, MockGripper, MockRobot, MockWorld, make_mock_devices

__all__ = ["MockBoardConfig", "MockCamera", "MockConfig", "MockFault", "MockGripper", "MockRobot", "MockWorld",
           "make_mock_devices"]
