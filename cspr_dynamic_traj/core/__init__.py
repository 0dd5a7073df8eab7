"""The analytic core: numpy only, never imports rclpy."""

from .ellipse import Ellipse, GeometricEllipse
from .errors import InvalidInput
from .periodic import check_batch, check_periodic, natural_frequency, PeriodicCheck
from .robot import Limits, Robot

__all__ = ['Ellipse', 'GeometricEllipse', 'InvalidInput', 'Limits', 'PeriodicCheck', 'Robot',
           'check_batch', 'check_periodic', 'natural_frequency']
