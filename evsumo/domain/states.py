"""States of cars, trips and chargers (paper §3), as small integer codes for numpy arrays."""

from enum import IntEnum


class CarState(IntEnum):
    IDLE = 0
    DRIVING_WITHOUT_PASSENGER = 1
    DRIVING_WITH_PASSENGER = 2
    DRIVING_TO_CHARGER = 3
    WAITING_FOR_CHARGER = 4
    CHARGING = 5


class TripState(IntEnum):
    UNAVAILABLE = 0
    WAITING = 1
    MATCHED = 2
    RENEGED = 3
    COMPLETED = 4
    FAILED = 5


class ChargerState(IntEnum):
    AVAILABLE = 0
    BUSY = 1


#: Car state changes the engine may make; anything else is a bug (checked by the tests).
LEGAL_CAR_TRANSITIONS = {
    CarState.IDLE: {CarState.DRIVING_WITHOUT_PASSENGER, CarState.DRIVING_TO_CHARGER},
    CarState.DRIVING_WITHOUT_PASSENGER: {CarState.DRIVING_WITH_PASSENGER, CarState.IDLE},
    CarState.DRIVING_WITH_PASSENGER: {CarState.IDLE},
    CarState.DRIVING_TO_CHARGER: {CarState.WAITING_FOR_CHARGER, CarState.IDLE},
    CarState.WAITING_FOR_CHARGER: {CarState.CHARGING, CarState.IDLE},
    CarState.CHARGING: {CarState.IDLE},
}
