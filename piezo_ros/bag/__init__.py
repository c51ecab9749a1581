"""piezo_ros.bag: rosbag2 reading, writing, inspection and import via rosbags (no rclpy).

Public face (docs/CONTRACTS.md "bag"): ``make_typestore``, ``parse_selector``,
``read_series`` -> ``Series`` (``t``, ``values``, ``t_log`` [s]), ``BagWriter``,
``write_series_bag``; plus ``open_bag``/``read_messages``, ``bag_info``, ``import_to_bag``,
``resample`` and the error types.
"""

from __future__ import annotations

from piezo_ros.bag.export import Table, align_union, resample, write_csv, write_npz, write_table
from piezo_ros.bag.importer import ImportResult, import_to_bag, load_sources, parse_mapping
from piezo_ros.bag.info import BagInfo, TopicStats, bag_info, format_info
from piezo_ros.bag.reader import (
    Bag,
    Message,
    PartialReadError,
    Series,
    TopicMeta,
    open_bag,
    read_messages,
    read_series,
)
from piezo_ros.bag.selector import Selector, SelectorError, parse_selector
from piezo_ros.bag.typestore import find_msg_dirs, make_typestore
from piezo_ros.bag.writer import BagWriter, default_message, make_qos, set_field, write_series_bag

__all__ = [
    "Bag",
    "BagInfo",
    "BagWriter",
    "ImportResult",
    "Message",
    "PartialReadError",
    "Selector",
    "SelectorError",
    "Series",
    "Table",
    "TopicMeta",
    "TopicStats",
    "align_union",
    "bag_info",
    "default_message",
    "find_msg_dirs",
    "format_info",
    "import_to_bag",
    "load_sources",
    "make_qos",
    "make_typestore",
    "open_bag",
    "parse_mapping",
    "parse_selector",
    "read_messages",
    "read_series",
    "resample",
    "set_field",
    "write_csv",
    "write_npz",
    "write_series_bag",
    "write_table",
]
