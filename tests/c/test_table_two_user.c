/* The second translation unit of test_table_two.c: uses both tables through the declarations. */
#include "left_table.h"
#include "right_table.h"

long two_tables_user(void);

long two_tables_user(void)
{
    return (long)left_table[LEFT_TABLE_ROWS - 1][0] + (long)right_table[RIGHT_TABLE_ROWS - 1][0];
}
